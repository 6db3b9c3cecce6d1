"""HTTP edge of vehicle models, vehicles and tokens (admin)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Response

from app.deps import AdminDep, ReaderDep, SessionDep
from app.inputs import StoredText
from app.vehicles import service
from app.vehicles.schemas import TokenIn, TokenOut, VehicleIn, VehicleModelIn, VehicleModelOut, VehicleOut

router = APIRouter(prefix="/v1", tags=["vehicles"])


@router.post("/vehicle-models", status_code=201, response_model=VehicleModelOut)
def create_vehicle_model(body: VehicleModelIn, session: SessionDep, _admin: AdminDep) -> dict[str, Any]:
    return service.model_out(service.register_model(session=session, body=body.model_dump(exclude_none=True)))


@router.get("/vehicle-models/{model_id}", response_model=VehicleModelOut)
def get_vehicle_model(model_id: StoredText, session: SessionDep, _p: ReaderDep) -> dict[str, Any]:
    return service.model_out(service.get_model(session=session, model_id=model_id))


@router.post("/vehicles", status_code=201, response_model=VehicleOut)
def create_vehicle(body: VehicleIn, session: SessionDep, _admin: AdminDep) -> VehicleOut:
    vehicle, raw = service.register_vehicle(session=session, vehicle_model_id=body.vehicle_model_id, label=body.label)
    return VehicleOut(id=vehicle.id, token=raw, vehicle_model_id=vehicle.vehicle_model_id, label=vehicle.label)


@router.delete("/vehicles/{vehicle_id}", status_code=204)
def delete_vehicle(vehicle_id: StoredText, session: SessionDep, _admin: AdminDep) -> Response:
    service.revoke_vehicle(session=session, vehicle_id=vehicle_id)
    return Response(status_code=204)


@router.post("/tokens", status_code=201, response_model=TokenOut)
def create_token(body: TokenIn, session: SessionDep, _admin: AdminDep) -> TokenOut:
    row, raw = service.create_viewer_token(session=session, label=body.label)
    return TokenOut(id=row.id, token=raw, role=row.role)


@router.delete("/tokens/{token_id}", status_code=204)
def delete_token(token_id: StoredText, session: SessionDep, _admin: AdminDep) -> Response:
    service.revoke_token(session=session, token_id=token_id)
    return Response(status_code=204)
