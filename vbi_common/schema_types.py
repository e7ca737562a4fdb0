"""The scenario schema's building blocks: a strict base model and the float types (no other concern here)."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegativeFloat = Annotated[float, Field(ge=0, allow_inf_nan=False)]
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]


class Strict(BaseModel):
    """Base: unknown keys are errors, numbers must be numbers (no '1.0' strings)."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)
