"""Observer designs of vehicle models: synthesised once, stored, discretised per sample rate by workers.

A design is continuous-time (``estimator.observer``), so one per axle serves every sample rate: it is
synthesised when a model is registered (:func:`synthesise_axles`, ``POST /v1/vehicle-models``) and kept
in ``observer_designs``. A worker reads it (:func:`axle_chain`), keeps it in memory and lets
``estimator.chain.chain_for`` discretise and cache it per rate. A model registered before designs were
stored has none: the first worker that needs it synthesises it and stores it, so a fleet synthesises
each model once, not once per process and per rate. What a worker keeps in memory is the
``designs`` of its ``app.processing_context.ProcessingContext`` (a :class:`DesignMemo`).

A synthesis that runs out of time raises ``SynthesisTimeout``: transient (a loaded machine), not the
model's fault; the caller may retry (registration answers 503 with Retry-After).
"""

from __future__ import annotations

import hashlib
import json
import logging

from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from app.processing_context import DesignMemo, default_context
from app.vehicles.models import ObserverDesignRow, Vehicle
from estimator.chain import RoadChain, chain_for
from estimator.observer import (
    DESIGN_FORMAT_VERSION,
    ObserverDesign,
    ObserverWeights,
    design_observer,
)
from estimator.vehicle import QuarterCar, VehicleModel

log = logging.getLogger("roadahead.designs")

#: The observer the service runs (the thesis' H-infinity design).
KIND = "hinf"
#: Wall-clock bound on one synthesis [s] (``estimator.observer.hinf_observer``'s ``timeout_s``).
SYNTHESIS_TIMEOUT_S = 30.0
AXLES = ("front", "rear")


def car_key(car: QuarterCar) -> str:
    """Digest of the quarter car's parameters: a stored design is only used for the car it was made for."""
    h = hashlib.sha256()
    for part in car.key():
        h.update(part if isinstance(part, bytes) else repr(float(part)).encode())
    return h.hexdigest()


def weights_key(weights: ObserverWeights) -> str:
    """Digest of the design weights (defaults change: a design made with other weights is made again)."""
    return hashlib.sha256(json.dumps(weights.to_dict(), sort_keys=True).encode()).hexdigest()


def synthesise_axles(model: VehicleModel, *, timeout_s: float = SYNTHESIS_TIMEOUT_S) -> dict[str, ObserverDesign]:
    """One design per axle; an axle equal to one already designed (``rear`` omitted) shares its design.

    Raises ``SynthesisError`` (``SynthesisTimeout`` past ``timeout_s``) with the axle in ``exc.axle``.
    """
    designs: dict[str, ObserverDesign] = {}
    for axle in AXLES:
        car = model.axle(axle)
        same = next((designs[a] for a in designs if model.axle(a).key() == car.key()), None)
        if same is None:
            try:
                same = design_observer(car, KIND, timeout_s=timeout_s)
            except Exception as exc:
                exc.axle = axle  # type: ignore[attr-defined]  # tagged on whatever error, for the caller
                raise
        designs[axle] = same
    return designs


def design_row(*, vehicle_model_id: str, axle: str, car: QuarterCar, design: ObserverDesign) -> ObserverDesignRow:
    return ObserverDesignRow(vehicle_model_id=vehicle_model_id, axle=axle, kind=design.kind,
                             format_version=DESIGN_FORMAT_VERSION, car_key=car_key(car),
                             weights_key=weights_key(design.weights), gamma=design.gamma, design=design.to_dict())



def stored_design(*, session: Session, vehicle_model_id: str, axle: str, car: QuarterCar) -> ObserverDesign | None:
    """The stored design of an axle, or None (none stored, or one of another format, car or weights)."""
    row = session.get(ObserverDesignRow, (vehicle_model_id, axle, KIND))
    if row is None or row.format_version != DESIGN_FORMAT_VERSION or row.car_key != car_key(car):
        return None
    design = ObserverDesign.from_dict(row.design)
    return design if weights_key(design.weights) == weights_key(ObserverWeights()) else None


def _store(*, session: Session, vehicle_model_id: str, axle: str, car: QuarterCar, design: ObserverDesign) -> None:
    """Write a design a worker synthesised, in its own transaction (the caller's holds the batch's work)."""
    with Session(bind=session.get_bind()) as own:
        own.merge(design_row(vehicle_model_id=vehicle_model_id, axle=axle, car=car, design=design))
        try:
            own.commit()
        except IntegrityError:  # another worker stored it first: theirs is as good
            own.rollback()


#: The designs of the default processing context (callers that pass no memo; tests clear it).
MEMO = default_context().designs


def axle_design(*, session: Session, vehicle_id: str, axle: str, car: QuarterCar,
                memo: DesignMemo | None = None) -> ObserverDesign:
    """The design of a vehicle's axle: in ``memo`` (default :data:`MEMO`), else stored, else synthesised
    once and stored."""
    memo = MEMO if memo is None else memo
    db = str(session.get_bind().engine.url)  # (a Connection or the Engine: the same URL)
    model_id = memo.model_of((db, vehicle_id))
    if model_id is None:
        model_id = session.execute(select(Vehicle.vehicle_model_id).where(Vehicle.id == vehicle_id)).scalar_one()
        memo.remember_model((db, vehicle_id), model_id)
    key = (db, model_id, axle)
    design = memo.design(key)
    if design is not None:
        return design
    with memo.making(key):
        design = memo.design(key)  # another thread made it while this one waited
        if design is None:
            design = stored_design(session=session, vehicle_model_id=model_id, axle=axle, car=car)
        if design is None:
            log.info("vehicle model %s %s axle: no stored design, synthesising it", model_id, axle)
            design = design_observer(car, KIND, timeout_s=SYNTHESIS_TIMEOUT_S)  # SynthesisTimeout: transient
            _store(session=session, vehicle_model_id=model_id, axle=axle, car=car, design=design)
        return memo.keep(key, design)


def axle_chain(*, session: Session, vehicle_id: str, axle: str, car: QuarterCar, sample_rate_hz: float,
               memo: DesignMemo | None = None) -> RoadChain:
    """The chain of a vehicle's axle at a rate: its design (:func:`axle_design`, ``memo``) discretised
    (``estimator.chain.chain_for``: cached per rate in memory)."""
    design = axle_design(session=session, vehicle_id=vehicle_id, axle=axle, car=car, memo=memo)
    return chain_for(car, sample_rate_hz, design=design)
