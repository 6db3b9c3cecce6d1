"""What a process that works on batches keeps in memory between them: one :class:`ProcessingContext`.

Its owner makes it and hands it to ``app.batches.processing.process_batch`` (``context=``): the app,
for its embedded worker threads (``app.main``); each embedded worker child process
(``app.worker.processes``) and each Celery worker process (``app.worker.celery_app``), one of its own;
``roadahead reprocess``, one per command. A caller that passes none
(tests, benchmarks, scripts) shares the process's default, :func:`default_context`.

What each part keeps, how much, and what makes an entry go:

* ``processors`` (:class:`ProcessorMemo`): the trip processors left by the last commits, by
  (database, vehicle, trip, corner), each with the trip state version its commit wrote. Taken (and
  so removed) by the trip's next chunk, used only while the stored state still has that version;
  at most 512, the least recently left dropped first.
* ``models`` (:class:`VehicleModelMemo`): the decoded vehicle models, by vehicle id (a vehicle keeps
  its model, a model row never changes); past 10,000 all are forgotten at once.
* ``designs`` (:class:`DesignMemo`): the observer designs read or made, by (database, model id,
  axle), and each vehicle's model id, by (database, vehicle id); unbounded (a fleet has few models),
  with one lock per missing design so that worker threads wait for one synthesis.

Shared by the owner's worker threads (each part is thread-safe). Light to import: no estimator.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the estimator (numpy, its compiled kernels): not at the server's start
    from estimator.observer import ObserverDesign
    from estimator.trip import TripProcessor
    from estimator.vehicle import VehicleModel

#: (database URL, vehicle id, trip id, corner)
ProcessorKey = tuple[str, str, str, str]


class ProcessorMemo:
    """The trip processors this process left after its last commits, by (database, vehicle, trip, corner).

    Each is kept with the version of the trip state its commit wrote. The next chunk of the trip takes it
    when the stored state still has that version (no other worker went on with the trip since), instead
    of reading and rebuilding the stored state. Taking removes it: a run that fails or loses its claim
    leaves nothing behind that the database does not hold. Bounded (least recently left first out).
    """

    def __init__(self, size: int = 512):
        self.size = size
        self._items: OrderedDict[ProcessorKey, tuple[int, TripProcessor]] = OrderedDict()
        self._lock = threading.Lock()

    def take(self, key: ProcessorKey, version: int | None) -> TripProcessor | None:
        with self._lock:
            hit = self._items.pop(key, None)
        return hit[1] if hit is not None and hit[0] == version else None

    def put(self, key: ProcessorKey, version: int, tp: TripProcessor) -> None:
        with self._lock:
            self._items[key] = (version, tp)
            self._items.move_to_end(key)
            while len(self._items) > self.size:
                self._items.popitem(last=False)

    def __len__(self) -> int:
        return len(self._items)

    def clear(self) -> None:
        with self._lock:
            self._items.clear()


class VehicleModelMemo:
    """Decoded vehicle models by vehicle id; past ``size`` entries all are forgotten at once."""

    def __init__(self, size: int = 10000):
        self.size = size
        self._items: dict[str, VehicleModel] = {}

    def get(self, vehicle_id: str) -> VehicleModel | None:
        return self._items.get(vehicle_id)

    def put(self, vehicle_id: str, model: VehicleModel) -> None:
        if len(self._items) > self.size:
            self._items.clear()
        self._items[vehicle_id] = model

    def __len__(self) -> int:
        return len(self._items)

    def clear(self) -> None:
        self._items.clear()


class DesignMemo:
    """Observer designs by (database, model id, axle) and model ids by (database, vehicle id), read or made.

    ``app.vehicles.designs.axle_design`` reads and fills it; unbounded, cleared only by :meth:`clear`.
    """

    def __init__(self) -> None:
        self._designs: dict[tuple[str, str, str], ObserverDesign] = {}
        self._model_of: dict[tuple[str, str], str] = {}
        self._lock = threading.Lock()
        self._making: dict[tuple[str, str, str], threading.Lock] = {}

    def model_of(self, key: tuple[str, str]) -> str | None:
        with self._lock:
            return self._model_of.get(key)

    def remember_model(self, key: tuple[str, str], model_id: str) -> None:
        with self._lock:
            self._model_of[key] = model_id

    def design(self, key: tuple[str, str, str]) -> ObserverDesign | None:
        with self._lock:
            return self._designs.get(key)

    def keep(self, key: tuple[str, str, str], design: ObserverDesign) -> ObserverDesign:
        """Remember ``design`` unless one is kept already; the one kept."""
        with self._lock:
            return self._designs.setdefault(key, design)

    def making(self, key: tuple[str, str, str]) -> threading.Lock:
        """One lock per design: worker threads needing the same missing design wait for one synthesis."""
        with self._lock:
            return self._making.setdefault(key, threading.Lock())

    def clear(self) -> None:
        with self._lock:
            self._designs.clear()
            self._model_of.clear()
            self._making.clear()


@dataclass(frozen=True)
class ProcessingContext:
    """The caches of one owner's batch processing (see the module's docstring)."""

    processors: ProcessorMemo = field(default_factory=ProcessorMemo)
    models: VehicleModelMemo = field(default_factory=VehicleModelMemo)
    designs: DesignMemo = field(default_factory=DesignMemo)

    def clear(self) -> None:
        """Forget everything (what a new process knows)."""
        self.processors.clear()
        self.models.clear()
        self.designs.clear()


_DEFAULT = ProcessingContext()


def default_context() -> ProcessingContext:
    """The context of callers that pass none (tests, benchmarks, scripts): one per process."""
    return _DEFAULT
