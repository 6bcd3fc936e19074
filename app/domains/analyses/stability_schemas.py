"""Bodies of the stability analyses (issue 4): b_max and lobes, root loci, PD optimum.

Units: a stored model's numbers are in its own units (``units`` of the model), so b_max is
in its force per length (``b_max_unit``, e.g. "N/mm") and depths in its length unit; a rig
is SI (b_max in N/m, K_D in N s/m). Frequencies are rad/s, spindle speeds rev/min.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from app.domains.analyses.schemas import AnalysisMeta
from app.domains.responses import ComplexValue, NamedModeRead, ResponseModel
from app.domains.validation import Name


class MillingChannel(BaseModel):
    """One direction's (output, input) channel of the milling lobes."""

    model_config = ConfigDict(extra="forbid")

    output: Name = Field(description="Output name (a displacement), e.g. 'y_t'.")
    input: Name = Field(description="Input name (a force), e.g. 'w'.")


class MillingRequest(BaseModel):
    """Milling in the zero-order approximation (Altintas and Budak 1995)."""

    model_config = ConfigDict(extra="forbid")

    teeth: int = Field(ge=1, le=200, description="Number of teeth N.")
    K_t_N_per_mm2: float = Field(gt=1e-9, le=1e9, description="Tangential cutting coefficient K_t, N/mm^2.")
    K_r: float = Field(ge=0, le=10, description="Radial-to-tangential ratio K_n / K_t.")
    radial_immersion: float = Field(gt=0, le=1, description="a_e / D; 1 is slotting.")
    mode: Literal["up", "down"] = Field(default="down", description="Up (conventional) or down (climb) milling.")
    x_channel: MillingChannel | None = Field(default=None, description="Feed-direction channel (default output/input of "
                                      "the request, i.e. the turning channel).")
    y_channel: MillingChannel | None = Field(default=None, description="Normal-direction channel; omitted: rigid.")
    measurement_id: int | None = Field(default=None, ge=1, le=2**31 - 1, description="Take the two directions' "
                                       "transfer functions from this stored measurement (its first excitation "
                                       "level and its units) instead of the model.")


class StabilityRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    output: Name = Field(default="y_t", description="Output (tool-tip displacement).")
    input: Name = Field(default="w", description="Input (cutting force).")
    cutting_coefficient_N_per_mm2: float | None = Field(
        default=None, gt=1e-9, le=1e9, description="Specific cutting force K_f (N/mm^2); gives depth_limit and lobes in "
        "length units. Without it b_lim is K_f b in force per length, as b_max.")
    teeth: int | None = Field(default=None, ge=1, le=200, description="Teeth per revolution for the lobe speeds "
                              "(1 in turning).")
    lobes: int | None = Field(default=None, ge=1, le=400, description="Number of lobes k = 0.. (default: all "
                              "reaching the speed range).")
    spindle_speed_rpm: list[float] | None = Field(default=None, min_length=2, max_length=2,
                                                  description="[min, max] spindle speed of the diagram, rev/min.")
    envelope_points: int = Field(default=500, ge=2, le=5000, description="Speeds of the envelope.")
    milling: MillingRequest | None = Field(default=None, description="Also compute zero-order milling lobes.")



class RootLocusRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    input: Name = Field(description="Loop input u in u = -k y.")
    output: Name = Field(description="Loop output y.")
    gain_min: float = Field(default=0.0, ge=-1e15, le=1e15, description="Lowest gain k.")
    gain_max: float = Field(default=1.0, ge=-1e15, le=1e15, description="Highest gain k.")
    points: int = Field(default=200, ge=2, le=5000, description="Linearly spaced gains (refinement adds more).")
    radius_rad_s: float | None = Field(default=None, gt=0, description="Return only branches that come within "
                                       "this distance of the origin (all when omitted).")


class RigRootLocusRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    kd_min: float = Field(default=0.0, ge=0, le=1e9, description="Lowest K_D, N s/m.")
    kd_max: float | None = Field(default=None, gt=0, le=1e9, description="Highest K_D, N s/m (default 5 x the rig's "
                                 "base K_D).")
    points: int = Field(default=200, ge=2, le=5000)
    radius_rad_s: float | None = Field(default=5000.0, gt=0, description="Return only branches within this "
                                       "distance of the origin (default 5000 rad/s; null: all).")



class PDOptimumRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    kd_min: float | None = Field(default=None, ge=0, le=1e9, description="Lowest K_D searched, N s/m (default 2 % of "
                                 "the base K_D).")
    kd_max: float | None = Field(default=None, gt=0, le=1e9, description="Highest K_D, N s/m (default 5 x the base, "
                                 "extended while the damping maximum sits at the end).")
    points: int = Field(default=41, ge=3, le=401, description="K_D grid of the curves.")
    output: Name = "y_t"
    input: Name = "w"
    run_as_job: bool = Field(default=False, description="Run as a background job: 202 with the job "
                             "(GET /api/v1/jobs/{id} for progress and the result).")


# ------------------------------------------------------------------ answers


class Lobe(ResponseModel):
    """One stability lobe k: the limiting depth along the spindle speeds where the chatter
    frequencies meet the phase condition."""

    k: int = Field(description="Lobe number (whole vibration waves between two teeth).")
    spindle_speed_rpm: list[float] = Field(description="Spindle speeds, rev/min.")
    b_lim: list[float] = Field(description="Limiting depth at each speed, in b_lim_unit.")
    chatter_frequency_rad_s: list[float] = Field(description="Chatter frequency at each speed, rad/s.")


class LobeEnvelope(ResponseModel):
    """The stability boundary: the lowest b_lim over the lobes on a speed grid."""

    spindle_speed_rpm: list[float] = Field(description="Speed grid, rev/min.")
    b_lim: list[float | None] = Field(description="Boundary at each speed, in b_lim_unit; null where no chatter "
                                      "frequency meets the phase condition (no limit).")


class MillingSetupRead(ResponseModel):
    """The milling set-up the lobes were computed for."""

    OMIT_WHEN_UNSET = frozenset({"measurement_id"})

    teeth: int = Field(description="Number of teeth N.")
    K_t: float = Field(description="Tangential cutting coefficient in the model's (or measurement's) force per "
                       "length squared.")
    K_r: float = Field(description="Radial-to-tangential ratio K_n / K_t.")
    radial_immersion: float = Field(description="a_e / D; 1 is slotting.")
    mode: Literal["up", "down"] = Field(description="Up (conventional) or down (climb) milling.")
    K_t_N_per_mm2: float = Field(description="K_t as requested, N/mm^2.")
    x_channel: list[str] = Field(min_length=2, max_length=2, description="[output, input] of the feed direction.")
    y_channel: list[str] | None = Field(min_length=2, max_length=2,
                                        description="[output, input] of the normal direction; null: rigid.")
    measurement_id: int | None = Field(default=None, description="The stored measurement whose FRFs were used "
                                       "(present only for lobes from a measurement).")


class MillingLobesRead(ResponseModel):
    """Zero-order milling lobes (Altintas and Budak 1995)."""

    lobes: list[Lobe]
    envelope: LobeEnvelope
    asymptote: float = Field(description="Lowest b_lim over all speeds, in b_lim_unit.")
    b_lim_unit: str = Field(description="Unit of the depths (the model's or measurement's length unit).")
    teeth: int = Field(description="Teeth N of the lobe speeds.")
    setup: MillingSetupRead
    method: str = Field(description="How the lobes were computed (zero-order approximation, model or measured FRFs).")


class StabilityRead(ResponseModel):
    """b_max of the channel (eq. 5.1-5.2), turning lobes with their envelope, optionally milling lobes."""

    b_max: float = Field(description="-1 / (2 min Re G): force per length in the model's units (b_max_unit).")
    b_max_unit: str = Field(description='Force per length of the model, e.g. "N/mm".')
    chatter_frequency_rad_s: float = Field(description="Frequency of min Re G, rad/s.")
    min_real_part: float = Field(description="min Re G over frequency, in the model's length per force.")
    depth_limit: float | None = Field(description="b_max / K_f in the model's length unit (null without K_f).")
    depth_limit_unit: str | None = Field(description="Length unit of depth_limit (null without K_f).")
    cutting_coefficient: float | None = Field(
        description="K_f in the model's force per length squared (null without cutting_coefficient_N_per_mm2).")
    cutting_coefficient_N_per_mm2: float | None = Field(description="K_f as requested, N/mm^2.")
    output: str = Field(description="Output of the channel (a displacement).")
    input: str = Field(description="Input of the channel (the cutting force).")
    local_minima_rad_s: list[float] = Field(
        description="Refined local minima of Re G that could hold the global one, rad/s (ascending).")
    verified_rtol: float = Field(description="Relative disagreement of G at the chatter frequency between the fast "
                                 "evaluation and a dense direct solve.")
    lobes: list[Lobe] = Field(description="Turning lobes k = 0, 1, ... that reach the speed range.")
    envelope: LobeEnvelope
    asymptote: float = Field(description="Lowest b_lim over all speeds (b_max / K_f in turning), in b_lim_unit.")
    b_lim_unit: str = Field(description="The model's length unit with K_f; else its force per length (b_lim = K_f b).")
    teeth: int = Field(description="Teeth N of the lobe speeds (1 in turning).")
    milling: MillingLobesRead | None = Field(description="Milling lobes, when the request asked for them.")
    analysis: AnalysisMeta


class RootLocusBranch(ResponseModel):
    """One closed-loop pole followed along the gains (1/s)."""

    real: list[float] = Field(description="Real part at each gain, 1/s.")
    imag: list[float] = Field(description="Imaginary part at each gain, rad/s.")
    label: str | None = Field(description="tool_bending, pitching or null.")
    mode: str | None = Field(default=None, description='The mode the branch continues: "tool", "pitching", '
                             '"mode_<k>" (both members of a pair; null: not named; docs/modes.md).')


class RootLocusBase(ResponseModel):
    gains: list[float] = Field(description="The gains, ascending (refinement may insert some).")
    gain_name: str = Field(description='Name of the gain: "k" (u = -k y) or "kd_Ns_per_m".')
    branches: list[RootLocusBranch] = Field(description="Branches within radius_rad_s of the origin, and every "
                                            "labelled one.")
    open_loop_poles: list[ComplexValue] = Field(description="Poles at zero gain (within the radius), 1/s.")
    zeros: list[ComplexValue] = Field(description="Where the branches end as the gain grows (within the radius), 1/s.")
    n_branches_total: int = Field(description="Number of branches before the radius filter.")
    radius_rad_s: float | None = Field(description="The radius filter, rad/s (null: all branches).")
    direct_check_max_rel_error: float = Field(description="Largest relative difference from a direct eigenvalue "
                                              "solve at the checked gains.")
    direct_check_gains: int = Field(description="Gains checked against the direct solve.")
    direct_check_tolerance_ratio: float = Field(description="Worst difference over its tolerance (<= 1).")
    inserted_gains: int = Field(description="Gains inserted by refinement where branches moved too far.")
    fallback_gains: int = Field(description="Gains where tracking fell back to a direct solve.")
    modes: list[NamedModeRead] = Field(default_factory=list, description="The named modes where the branches were "
                                       "named (the first gain of a model locus, the base K_D of a rig's).")
    mode_rules: dict[str, str] = Field(default_factory=dict, description="Each naming rule in words.")
    analysis: AnalysisMeta


class RootLocusRead(RootLocusBase):
    """Root locus of the static loop u = -k y on one channel of a model."""

    input: str = Field(description="Loop input u.")
    output: str = Field(description="Loop output y.")


class RigRootLocusRead(RootLocusBase):
    """Root locus over the first actuator's derivative gain K_D (eqs. 5.7-5.9)."""

    kd_base_Ns_per_m: float = Field(description="The rig's own K_D, N s/m (always one of the gains).")
    kd_unit: str = Field(description='"N s/m".')


class KdCurve(ResponseModel):
    """Tool-mode damping and b_max over a K_D grid (for plotting)."""

    kd: list[float] = Field(description="K_D, N s/m.")
    zeta: list[float] = Field(description="Tool-mode damping ratio at each K_D.")
    b_max: list[float] = Field(description="b_max at each K_D, in b_max_unit.")


class Pinning(ResponseModel):
    """The transmission zero the tool branch approaches as K_D grows."""

    zero: ComplexValue | None = Field(description="The zero (1/s), or null when none was found.")
    kd: float = Field(description="The large K_D the branch was followed to, N s/m.")
    distance_rad_s: float = Field(description="Remaining |pole - zero| there, rad/s.")


class PublishedComparison(ResponseModel):
    """The source's published b_max (Table 5.2) next to this rig's values."""

    b_max_base_N_per_mm: float = Field(description="Published b_max of the base design, N/mm.")
    b_max_opt_N_per_mm: float = Field(description="Published b_max at the optimum, N/mm.")
    ratio: float = Field(description="Published optimum over base.")
    b_max_base_here_N_per_mm: float | None = Field(description="This rig's base b_max in N/mm (null if the unit "
                                                   "does not convert).")
    b_max_opt_here_N_per_mm: float | None = Field(description="This rig's optimal b_max in N/mm.")


class PDOptimumRead(ResponseModel):
    """K_D of maximal tool-mode damping and of maximal b_max, b_max there and at the base design."""

    kd_opt: float = Field(description="K_D of maximal tool-mode damping, N s/m.")
    zeta_opt: float = Field(description="Tool-mode damping ratio at kd_opt.")
    pole_opt: ComplexValue = Field(description="Tool-mode pole at kd_opt, 1/s.")
    b_max_at_opt: float = Field(description="b_max at kd_opt, in b_max_unit.")
    kd_base: float = Field(description="The rig's own K_D, N s/m.")
    zeta_base: float = Field(description="Tool-mode damping ratio at kd_base.")
    b_max_base: float = Field(description="b_max at kd_base, in b_max_unit.")
    kd_for_max_b_max: float = Field(description="K_D maximising b_max itself, N s/m.")
    b_max_max: float = Field(description="b_max at kd_for_max_b_max, in b_max_unit.")
    b_max_unit: str = Field(description='Force per length of the rig model ("N/m").')
    kd_unit: str = Field(description='"N s/m".')
    ratio_opt_to_base: float = Field(description="b_max_at_opt / b_max_base.")
    kd_difference_b_max_vs_damping: float = Field(description="kd_for_max_b_max - kd_opt, N s/m.")
    chatter_frequency_at_opt_rad_s: float = Field(description="Chatter frequency at kd_opt, rad/s.")
    chatter_frequency_base_rad_s: float = Field(description="Chatter frequency at kd_base, rad/s.")
    curve: KdCurve
    interior_damping_maximum: bool = Field(description="The damping maximum lies strictly inside the K_D range.")
    pinning: Pinning
    kd_range: list[float] = Field(min_length=2, max_length=2, description="[lowest, highest] K_D searched, N s/m.")
    published: PublishedComparison
    tracked_mode: NamedModeRead | None = Field(default=None, description="The mode whose damping is optimised: the "
                                               "tool mode at the base K_D, continued along K_D (docs/modes.md).")
    modes: list[NamedModeRead] = Field(default_factory=list, description="The rig's named modes at the base K_D.")
    mode_rules: dict[str, str] = Field(default_factory=dict, description="Each naming rule in words.")
    analysis: AnalysisMeta
