"""Building blocks of the response bodies (the ``*Read`` schemas of every domain).

Response models declare every key an answer has (``extra="forbid"``: the OpenAPI document
says ``additionalProperties: false``, and an undeclared key is caught by
``tests/api/test_contract.py`` rather than silently published or dropped). A few keys are
present in some answers only (for example ``setup.measurement_id`` of milling lobes from
a stored measurement): a model lists them in ``OMIT_WHEN_UNSET`` and they are left out of
the JSON when the service did not give them, so the JSON an endpoint returns is exactly
the dict its service built.
"""

from __future__ import annotations

from typing import Any, ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field, SerializerFunctionWrapHandler, model_serializer


class ResponseModel(BaseModel):
    """Base of the response bodies: no undeclared keys; ``OMIT_WHEN_UNSET`` keys only when given."""

    model_config = ConfigDict(extra="forbid")

    #: Optional keys left out of the JSON when the service did not set them.
    OMIT_WHEN_UNSET: ClassVar[frozenset[str]] = frozenset()

    # no return annotation: pydantic would take it as the serialised schema (``Any`` gives ``{}``)
    @model_serializer(mode="wrap")
    def _omit_unset(self, handler: SerializerFunctionWrapHandler):  # type: ignore[no-untyped-def]  # noqa: ANN202
        data: Any = handler(self)
        if self.OMIT_WHEN_UNSET and isinstance(data, dict):
            for key in self.OMIT_WHEN_UNSET - self.model_fields_set:
                data.pop(key, None)
        return data


class ComplexValue(ResponseModel):
    """A complex number split into its parts (a pole or zero: 1/s)."""

    real: float = Field(description="Real part.")
    imag: float = Field(description="Imaginary part.")


class NamedModeRead(ResponseModel):
    """One oscillating mode's identity: its name and how it was decided (docs/modes.md)."""

    OMIT_WHEN_UNSET = frozenset({"omega_n_rad_s", "zeta", "rule", "confidence", "distance_rad_s", "pole_real",
                                 "pole_imag", "participation"})

    name: str | None = Field(description='"tool", "pitching", "mode_<k>", "controller_<k>"; null when undecided.')
    identity: Literal["named", "ambiguous", "controller_state"] = Field(
        description="named: the rule decided; ambiguous: it did not (see reason); controller_state: created by a "
                    "controller.")
    reason: str = Field(description="How the name was decided, with the numbers.")
    omega_n_rad_s: float | None = Field(default=None, description="Natural frequency, rad/s.")
    zeta: float | None = Field(default=None, description="Damping ratio.")
    pole_real: float | None = Field(default=None, description="Re p, 1/s.")
    pole_imag: float | None = Field(default=None, description="Im p, rad/s.")
    rule: str | None = Field(default=None, description="energy_share, participation, frequency_order, continuation, "
                             "kept_by_reduction or frequency_and_shape.")
    confidence: float | None = Field(default=None, description="The rule's margin: participation ratio margin, "
                                     "smallest MAC of a continuation or match, energy share.")
    participation: dict[str, float] | None = Field(default=None, description="Residue shares at y_t and y_a.")
    distance_rad_s: float | None = Field(default=None, description="From the chatter frequency (limiting_mode).")


class ChannelRef(ResponseModel):
    """One (output, input) channel of a model or measurement."""

    output: str = Field(description="Output name.")
    input: str = Field(description="Input name.")
