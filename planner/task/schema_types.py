"""The value types every part of the task schema uses: numbers that are not booleans, formulas
given as numbers, and models that forbid unknown keys and are frozen."""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, WithJsonSchema


def _not_bool(v: Any) -> Any:
    if isinstance(v, bool):
        raise ValueError(f"expected a number, got {v}")
    return v


def _expression_text(v: Any) -> Any:
    # a constant coordinate may be written as a number
    return repr(float(v)) if isinstance(v, (int, float)) and not isinstance(v, bool) else v


Num = Annotated[float, BeforeValidator(_not_bool)]
Int = Annotated[int, BeforeValidator(_not_bool)]
ExpressionText = Annotated[str, BeforeValidator(_expression_text),
                           WithJsonSchema({"anyOf": [{"type": "string"}, {"type": "number"}]})]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


NonNegative = Annotated[float, BeforeValidator(_not_bool), Field(ge=0)]
Positive = Annotated[Num, Field(gt=0)]
