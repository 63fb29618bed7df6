"""The schema's base: the error every validator raises, the strict model, and the lists of allowed values
that more than one layer reads (one home each)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict

#: The parameter profiles (profiles/<name>.yaml; ``profile:`` in params.yaml).
PROFILES = ("smoke", "default", "paper")
#: The learners' torch devices (``policy.device``).
DEVICES = ("cpu", "auto", "cuda")


class ConfigError(ValueError):
    """Params failed validation; the message names each offending key."""


class Strict(BaseModel):
    """A params section: unknown keys, coerced types and mutation are refused."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)
