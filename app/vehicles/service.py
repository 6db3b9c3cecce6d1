"""Registering vehicle models, vehicles and viewer tokens."""

from __future__ import annotations

import re
import uuid
from typing import Any

from sqlalchemy.orm import Session

from app.auth.models import Token
from app.auth.service import create_token, revoke
from app.db import iso_utc, utcnow
from app.errors import Invalid, NotFound, Unavailable
from app.vehicles.models import Vehicle, VehicleModelRow

#: Retry-After of a registration whose synthesis ran out of time [s] (about one synthesis bound).
SYNTHESIS_RETRY_AFTER_S = 30


def register_model(*, session: Session, body: dict[str, Any]) -> VehicleModelRow:
    """Validate the model, synthesise each axle's observer and store both.

    Raises :class:`~app.errors.Invalid` (a bad field, an axle without an observer) or
    :class:`~app.errors.Unavailable` (the synthesis ran out of time: retry the same body later).
    """
    # the estimator (numpy, its kernels; scipy and slycot for a synthesis) on first use, off the start path
    from app.vehicles import designs
    from estimator.observer import SynthesisError, SynthesisTimeout
    from estimator.vehicle import VehicleModel, VehicleModelError

    try:
        vm = VehicleModel.from_dict(body)
    except VehicleModelError as exc:
        raise Invalid(str(exc), field=_error_path(str(exc)), message=str(exc)) from None
    try:
        axle_designs = designs.synthesise_axles(vm, timeout_s=designs.SYNTHESIS_TIMEOUT_S)
    except SynthesisTimeout as exc:  # the machine's load, not the model: try again later
        raise Unavailable(f"axles.{exc.axle}: {exc}; try again later",
                          retry_after_s=SYNTHESIS_RETRY_AFTER_S) from None
    except SynthesisError as exc:
        detail = f"axles.{exc.axle}: the observer cannot be synthesised for this axle: {exc}"
        raise Invalid(detail, field=f"$.axles.{exc.axle}", message=str(exc), gamma=exc.gamma) from None
    row = VehicleModelRow(id=str(uuid.uuid4()), name=vm.name, body=vm.to_dict())
    session.add(row)
    session.flush()
    for axle, design in axle_designs.items():
        session.add(designs.design_row(vehicle_model_id=row.id, axle=axle, car=vm.axle(axle), design=design))
    session.commit()
    return row


def _error_path(message: str) -> str:
    """``"axles.front: damper.force_n must ..."`` -> ``$.axles.front.damper.force_n`` (the bad field)."""
    where, sep, rest = message.partition(": ")
    if not sep or " " in where:
        where, rest = "", message
    field = re.match(r"([a-z_]+(?:\.[a-z_]+)*) (?:must|is) ", rest)
    parts = [p for p in (where, field.group(1) if field else "") if p]
    return "$." + ".".join(parts) if parts else "$"


def get_model(*, session: Session, model_id: str) -> VehicleModelRow:
    row = session.get(VehicleModelRow, model_id)
    if row is None:
        raise NotFound(f"vehicle model {model_id} not found")
    return row


def model_out(row: VehicleModelRow) -> dict[str, Any]:
    return {"id": row.id, "name": row.name, "axles": row.body["axles"], "created_at": iso_utc(row.created_at)}


def register_vehicle(*, session: Session, vehicle_model_id: str, label: str) -> tuple[Vehicle, str]:
    if session.get(VehicleModelRow, vehicle_model_id) is None:
        raise Invalid(f"vehicle_model_id {vehicle_model_id!r} does not exist", field="$.vehicle_model_id",
                      message="unknown vehicle model")
    vehicle = Vehicle(id=str(uuid.uuid4()), vehicle_model_id=vehicle_model_id, label=label)
    session.add(vehicle)
    session.flush()
    _token, raw = create_token(session=session, role="vehicle", label=label, vehicle_id=vehicle.id)
    session.commit()
    return vehicle, raw


def revoke_vehicle(*, session: Session, vehicle_id: str) -> None:
    vehicle = session.get(Vehicle, vehicle_id)
    if vehicle is None or vehicle.revoked_at is not None:
        raise NotFound(f"vehicle {vehicle_id} not found")
    vehicle.revoked_at = utcnow()
    for tok in session.query(Token).filter(Token.vehicle_id == vehicle_id, Token.revoked_at.is_(None)):
        tok.revoked_at = utcnow()
    session.commit()


def create_viewer_token(*, session: Session, label: str) -> tuple[Token, str]:
    row, raw = create_token(session=session, role="viewer", label=label)
    session.commit()
    return row, raw


def revoke_token(*, session: Session, token_id: str) -> None:
    if not revoke(session=session, token_id=token_id):
        raise NotFound(f"token {token_id} not found")
    session.commit()
