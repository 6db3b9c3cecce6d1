"""Request and response bodies of vehicle models, vehicles and tokens (one schema per direction)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, FiniteFloat

from app.inputs import StoredText


class DamperIn(BaseModel):
    velocity_mps: list[FiniteFloat] = Field(min_length=2)
    current_a: list[FiniteFloat] = Field(min_length=1)
    force_n: list[list[FiniteFloat]]


class AxleIn(BaseModel):
    sprung_mass_kg: float = Field(gt=0, allow_inf_nan=False)
    unsprung_mass_kg: float = Field(gt=0, allow_inf_nan=False)
    spring_stiffness_n_per_m: float = Field(gt=0, allow_inf_nan=False)
    tire_stiffness_n_per_m: float = Field(gt=0, allow_inf_nan=False)
    damper: DamperIn


class AxlesIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    front: AxleIn
    rear: AxleIn | None = None


class VehicleModelIn(BaseModel):
    name: StoredText = Field(min_length=1, max_length=200)
    axles: AxlesIn


class VehicleModelOut(BaseModel):
    id: str
    name: str
    axles: dict[str, Any]
    created_at: str


class VehicleIn(BaseModel):
    vehicle_model_id: StoredText = Field(max_length=36)  # the String(36) key
    label: StoredText = Field("", max_length=200)


class VehicleOut(BaseModel):
    id: str
    token: str
    vehicle_model_id: str
    label: str = ""


class TokenIn(BaseModel):
    role: Literal["viewer"]
    label: StoredText = Field("", max_length=200)


class TokenOut(BaseModel):
    id: str
    token: str
    role: str
