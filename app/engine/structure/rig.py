"""A rig description (beam chain, actuators, sensors) to its PD closed loop (seed 5.1-5.3).

:class:`RigDescription` is the validated, frozen form of the JSON document users store
with ``POST /api/v1/rigs``; :func:`build_rig` turns it into the closed-loop state-space
model of eq. (5.9) with its modes, mode shapes and the K_D-affine form used by the root
locus (section 5.3).

Conventions (all SI: m, N, s, kg, Pa):

* Nodes are numbered from 1 at the base as in the source; a position is either
  ``{"node": i}`` or ``{"distance_m": x}`` from the base (between nodes the Hermite shape
  functions give the point's displacement and the consistent load of a point force).
* ``ks_N_per_m`` is the *magnitude* k_s >= 0 of an actuator's negative stiffness: the
  actuator force contains +k_s y (it pulls the armature away from centre), so the
  stiffness matrix becomes K + K_s with K_s = -k_s c^T c (eq. 5.5; the source writes
  K_s = k_s E_u C_a with k_s itself negative).
* Input forces act in the direction of positive displacement, B = [0; M^-1 E]; the
  source prints -M^-1 E in eq. (5.6), but its eq. (5.14) has positive input entries,
  which is the sign used here.
* Filtered PD (eq. 5.7) U_PD = -(K_P + K_D s / (tau_D s + 1)) Y is realised with one
  state x' = -x / tau_D + y, u_PD = (K_D / tau_D^2) x - (K_P + K_D / tau_D) y, which is
  affine in K_D (eq. 5.8); tau_D = 0 means an unfiltered derivative (no state).
* An actuator with ``controller = "cancelled"`` has its negative stiffness exactly
  cancelled by its own PD loop (the source's assumption for actuator 2): no net force
  apart from its input. Its derivative filter still runs on its local measurement; when
  ``tau_D_s > 0`` that filter state is kept in the model (it is observable from no
  output and acts on nothing; the source's 186 states count it).
"""

from __future__ import annotations

import copy
import json
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from typing import Any

import numpy as np
import numpy.typing as npt
import scipy.linalg

from app.engine.core.errors import InvalidParameterError
from app.engine.core.frequency import frequency_response
from app.engine.core.statespace import ComplexArray, FloatArray, StateSpace
from app.engine.structure.beam import BeamChain, reduce_dofs

SI_UNITS = {"length": "m", "force": "N", "time": "s"}
SENSOR_QUANTITIES = ("displacement", "velocity")
CONTROLLER_MODES = ("pd", "cancelled")


class RigDescriptionError(InvalidParameterError):
    """A rig description that cannot describe a physical rig (bad field, unknown name)."""

    code = "InvalidRigDescription"


# --------------------------------------------------------------------------- parsing helpers


def _obj(value: Any, path: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise RigDescriptionError(f"{path or 'the rig'} must be an object", field=path or None)
    return value


def _keys(value: Mapping[str, Any], path: str, allowed: Sequence[str]) -> None:
    extra = sorted(set(value) - set(allowed))
    if extra:
        where = f"{path}." if path else ""
        raise RigDescriptionError(
            f"unknown field {where}{extra[0]}; allowed here: {sorted(allowed)}", field=f"{where}{extra[0]}"
        )


def _num(value: Mapping[str, Any], key: str, path: str, *, positive: bool = False,
         nonneg: bool = False, default: float | None = None) -> float:
    full = f"{path}.{key}" if path else key
    if key not in value or value[key] is None:
        if default is not None:
            return default
        raise RigDescriptionError(f"{full} is required", field=full)
    v = value[key]
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise RigDescriptionError(f"{full} must be a number, got {v!r}", field=full)
    try:
        v = float(v)
    except OverflowError:  # an integer literal beyond the float range
        raise RigDescriptionError(f"{full} must be finite", field=full) from None
    if not np.isfinite(v):
        raise RigDescriptionError(f"{full} must be finite", field=full)
    if positive and v <= 0:
        raise RigDescriptionError(f"{full} must be positive, got {v:g}", field=full)
    if nonneg and v < 0:
        raise RigDescriptionError(f"{full} must be >= 0, got {v:g}", field=full)
    return v


def _str(value: Mapping[str, Any], key: str, path: str, default: str | None = None,
         choices: Sequence[str] | None = None) -> str:
    full = f"{path}.{key}" if path else key
    v = value.get(key, default)
    if v is None:
        raise RigDescriptionError(f"{full} is required", field=full)
    if not isinstance(v, str) or not v.strip():
        raise RigDescriptionError(f"{full} must be a non-empty string", field=full)
    if choices is not None and v not in choices:
        raise RigDescriptionError(f"{full} must be one of {list(choices)}, got {v!r}", field=full)
    return v


def _list(value: Mapping[str, Any], key: str, path: str, *, min_len: int = 0) -> list[Any]:
    full = f"{path}.{key}" if path else key
    v = value.get(key, [])
    if not isinstance(v, list):
        raise RigDescriptionError(f"{full} must be a list", field=full)
    if len(v) < min_len:
        raise RigDescriptionError(f"{full} needs at least {min_len} entr{'y' if min_len == 1 else 'ies'}", field=full)
    return v


def _header(d: Mapping[str, Any]) -> tuple[str, str, list[Any]]:
    """Units (SI only), name, description and assumptions of a rig document."""
    units = d.get("units", SI_UNITS)
    if not isinstance(units, Mapping) or dict(units) != SI_UNITS:
        raise RigDescriptionError(
            f"rig descriptions are in SI units {SI_UNITS}; convert lengths to m", field="units"
        )
    name = _str(d, "name", "", default="rig")
    description = d.get("description", "")
    if not isinstance(description, str):
        raise RigDescriptionError("description must be a string", field="description")
    assumptions = _list(d, "assumptions", "")
    if not all(isinstance(a, str) for a in assumptions):
        raise RigDescriptionError("assumptions must be a list of strings", field="assumptions")
    return name, description, assumptions


def _unique(names: Sequence[str], message: str, field: str) -> None:
    for i, nm in enumerate(names):
        if nm in names[:i]:
            raise RigDescriptionError(message.format(nm), field=field.format(i))


# --------------------------------------------------------------------------- description


@dataclass(frozen=True)
class Material:
    """An isotropic material: Young's modulus and density (SI)."""

    name: str
    E_Pa: float
    density_kg_per_m3: float

    @classmethod
    def parse(cls, name: str, raw: Any) -> Material:
        p = f"materials.{name}"
        m = _obj(raw, p)
        _keys(m, p, ["E_Pa", "density_kg_per_m3", "note"])
        return cls(str(name), _num(m, "E_Pa", p, positive=True), _num(m, "density_kg_per_m3", p, positive=True))

    def to_dict(self) -> dict[str, Any]:
        return {"E_Pa": self.E_Pa, "density_kg_per_m3": self.density_kg_per_m3}


@dataclass(frozen=True)
class Section:
    """A cross-section: rectangle b x h with the bending side named, or A and I given.

    For a rectangle the side named by ``bending_side`` is the thickness in the plane of
    bending t, the other the width w: A = b h, I = w t^3 / 12.
    """

    b_m: float | None = None
    h_m: float | None = None
    bending_side: str | None = None
    area_m2: float | None = None
    I_m4: float | None = None

    @property
    def area(self) -> float:
        if self.area_m2 is not None:
            return self.area_m2
        assert self.b_m is not None and self.h_m is not None
        return self.b_m * self.h_m

    @property
    def second_moment(self) -> float:
        if self.I_m4 is not None:
            return self.I_m4
        assert self.b_m is not None and self.h_m is not None
        t, w = (self.b_m, self.h_m) if self.bending_side == "b" else (self.h_m, self.b_m)
        return w * t**3 / 12.0

    @classmethod
    def parse(cls, raw: Any, path: str) -> Section:
        sec = _obj(raw, path)
        if "area_m2" in sec or "I_m4" in sec:
            _keys(sec, path, ["area_m2", "I_m4"])
            return cls(area_m2=_num(sec, "area_m2", path, positive=True), I_m4=_num(sec, "I_m4", path, positive=True))
        _keys(sec, path, ["b_m", "h_m", "bending_side"])
        return cls(b_m=_num(sec, "b_m", path, positive=True), h_m=_num(sec, "h_m", path, positive=True),
                   bending_side=_str(sec, "bending_side", path, choices=("b", "h")))

    def to_dict(self) -> dict[str, Any]:
        if self.area_m2 is not None:
            return {"area_m2": self.area_m2, "I_m4": self.I_m4}
        return {"b_m": self.b_m, "h_m": self.h_m, "bending_side": self.bending_side}


@dataclass(frozen=True)
class Segment:
    """A uniform stretch of the chain, split into ``elements`` equal beam elements."""

    part: str
    symbol: str
    length_m: float
    elements: int
    material: str
    section: Section

    @classmethod
    def parse(cls, raw: Any, i: int, material_names: Sequence[str]) -> Segment:
        """Segment ``i`` of the document (``segments[i]``), its material among ``material_names``."""
        p = f"segments[{i}]"
        s = _obj(raw, p)
        _keys(s, p, ["part", "symbol", "length_m", "elements", "material", "section", "note"])
        length = _num(s, "length_m", p, positive=True)
        el = s.get("elements")
        if (isinstance(el, bool) or not isinstance(el, int | float)
                or (isinstance(el, float) and not el.is_integer()) or int(el) < 1):
            raise RigDescriptionError(f"{p}.elements must be a positive whole number, got {el!r}",
                                      field=f"{p}.elements")
        mat = _str(s, "material", p)
        if mat not in material_names:
            raise RigDescriptionError(f"{p}.material {mat!r} is not among the materials {list(material_names)}",
                                      field=f"{p}.material")
        section = Section.parse(s.get("section"), f"{p}.section")
        return cls(_str(s, "part", p, default=f"segment {i}"), _str(s, "symbol", p, default=f"s{i}"),
                   length, int(el), mat, section)

    def to_dict(self) -> dict[str, Any]:
        return {
            "part": self.part, "symbol": self.symbol, "length_m": self.length_m,
            "elements": self.elements, "material": self.material, "section": self.section.to_dict(),
        }


@dataclass(frozen=True)
class Position:
    """A point on the chain: a 1-based node number (node 1 = base) or a distance (m)."""

    node: int | None = None
    distance_m: float | None = None

    @classmethod
    def parse(cls, raw: Any, pp: str, n_nodes: int, total_length_m: float, clamped: bool) -> Position:
        """A position on a chain of ``n_nodes`` nodes and ``total_length_m``; never the clamped base."""
        pos = _obj(raw, pp)
        _keys(pos, pp, ["node", "distance_m"])
        if ("node" in pos) == ("distance_m" in pos):
            raise RigDescriptionError(f"{pp} needs exactly one of node or distance_m", field=pp)
        if "node" in pos:
            nd = pos["node"]
            if isinstance(nd, bool) or not isinstance(nd, int) or not 1 <= nd <= n_nodes:
                raise RigDescriptionError(
                    f"{pp}.node {nd!r} is outside the structure (nodes 1 to {n_nodes})", field=f"{pp}.node")
            at_base = nd == 1
            result = cls(node=nd)
        else:
            x = _num(pos, "distance_m", pp)
            if x < 0 or x > total_length_m * (1 + 1e-12):
                raise RigDescriptionError(
                    f"{pp}.distance_m = {x:g} m is outside the structure (0 to {total_length_m:.6g} m)",
                    field=f"{pp}.distance_m")
            at_base = x == 0
            result = cls(distance_m=x)
        if at_base and clamped:
            raise RigDescriptionError(f"{pp} is the clamped base, which does not move", field=pp)
        return result

    def to_dict(self) -> dict[str, Any]:
        return {"node": self.node} if self.node is not None else {"distance_m": self.distance_m}


@dataclass(frozen=True)
class Support:
    """The base: ``clamped`` (v_1 = theta_1 = 0, section 5.1) or elastic ``springs``."""

    type: str = "clamped"
    k_translational_N_per_m: float = 0.0
    k_rotational_Nm_per_rad: float = 0.0

    @classmethod
    def parse(cls, raw: Any) -> Support:
        sup = _obj(raw, "support")
        _keys(sup, "support", ["type", "k_translational_N_per_m", "k_rotational_Nm_per_rad"])
        stype = _str(sup, "type", "support", default="clamped", choices=("clamped", "springs"))
        if stype == "clamped":
            return cls()
        kt = _num(sup, "k_translational_N_per_m", "support", positive=True)
        kr = _num(sup, "k_rotational_Nm_per_rad", "support", positive=True)
        return cls("springs", kt, kr)

    def to_dict(self) -> dict[str, Any]:
        if self.type == "clamped":
            return {"type": "clamped"}
        return {
            "type": "springs", "k_translational_N_per_m": self.k_translational_N_per_m,
            "k_rotational_Nm_per_rad": self.k_rotational_Nm_per_rad,
        }


@dataclass(frozen=True)
class Damping:
    """Structural damping (eq. 5.4): Rayleigh C = alpha M + beta K, or modal ratios.

    ``modal`` gives undamped structural mode r (1-based, of the supported structure
    without actuators) the ratio listed for it and every other mode ``other_zeta``.
    """

    type: str = "rayleigh"
    alpha_per_s: float = 0.0
    beta_s: float = 0.0
    modes: tuple[tuple[int, float], ...] = ()
    other_zeta: float = 0.0

    @classmethod
    def parse(cls, raw: Any) -> Damping:
        dm = _obj(raw, "damping")
        dtype = _str(dm, "type", "damping", default="rayleigh", choices=("rayleigh", "modal"))
        if dtype == "rayleigh":
            _keys(dm, "damping", ["type", "alpha_per_s", "beta_s"])
            return cls("rayleigh", _num(dm, "alpha_per_s", "damping", nonneg=True, default=0.0),
                       _num(dm, "beta_s", "damping", nonneg=True, default=0.0))
        _keys(dm, "damping", ["type", "modes", "other_zeta"])
        pairs = []
        for j, mz in enumerate(_list(dm, "modes", "damping")):
            pp = f"damping.modes[{j}]"
            mz = _obj(mz, pp)
            _keys(mz, pp, ["mode", "zeta"])
            mode = mz.get("mode")
            if isinstance(mode, bool) or not isinstance(mode, int) or mode < 1:
                raise RigDescriptionError(f"{pp}.mode must be a mode number >= 1", field=f"{pp}.mode")
            pairs.append((mode, _num(mz, "zeta", pp, nonneg=True)))
        return cls("modal", modes=tuple(pairs), other_zeta=_num(dm, "other_zeta", "damping", nonneg=True, default=0.0))

    def to_dict(self) -> dict[str, Any]:
        if self.type == "rayleigh":
            return {"type": "rayleigh", "alpha_per_s": self.alpha_per_s, "beta_s": self.beta_s}
        return {
            "type": "modal", "modes": [{"mode": m, "zeta": z} for m, z in self.modes],
            "other_zeta": self.other_zeta,
        }


@dataclass(frozen=True)
class Actuator:
    """A force actuator with negative stiffness and local filtered PD (eqs. 5.5, 5.7)."""

    name: str
    input: str
    position: Position
    ks_N_per_m: float
    controller: str
    kp_N_per_m: float
    kd_Ns_per_m: float
    tau_D_s: float

    @classmethod
    def parse(cls, raw: Any, i: int, position: Callable[[Any, str], Position]) -> Actuator:
        """Actuator ``i`` (``actuators[i]``); ``position`` parses a position on the chain."""
        p = f"actuators[{i}]"
        a = _obj(raw, p)
        _keys(a, p, ["name", "input", "position", "ks_N_per_m", "controller", "kp_N_per_m",
                     "kd_Ns_per_m", "tau_D_s", "note"])
        mode = _str(a, "controller", p, default="pd", choices=CONTROLLER_MODES)
        need = mode == "pd"
        return cls(
            _str(a, "name", p, default=f"actuator {i + 1}"), _str(a, "input", p),
            position(a.get("position"), f"{p}.position"),
            _num(a, "ks_N_per_m", p, nonneg=True, default=None if need else 0.0),
            mode,
            _num(a, "kp_N_per_m", p, nonneg=True, default=None if need else 0.0),
            _num(a, "kd_Ns_per_m", p, nonneg=True, default=None if need else 0.0),
            _num(a, "tau_D_s", p, nonneg=True, default=0.0),
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name, "input": self.input, "position": self.position.to_dict(),
            "ks_N_per_m": self.ks_N_per_m, "controller": self.controller,
            "kp_N_per_m": self.kp_N_per_m, "kd_Ns_per_m": self.kd_Ns_per_m, "tau_D_s": self.tau_D_s,
        }


@dataclass(frozen=True)
class Sensor:
    """A measured output: displacement or velocity of a point of the chain."""

    output: str
    position: Position
    quantity: str

    @classmethod
    def parse(cls, raw: Any, i: int, position: Callable[[Any, str], Position]) -> Sensor:
        """Sensor ``i`` (``sensors[i]``); ``position`` parses a position on the chain."""
        p = f"sensors[{i}]"
        s = _obj(raw, p)
        _keys(s, p, ["output", "position", "quantity", "note"])
        return cls(_str(s, "output", p), position(s.get("position"), f"{p}.position"),
                   _str(s, "quantity", p, default="displacement", choices=SENSOR_QUANTITIES))

    def to_dict(self) -> dict[str, Any]:
        return {"output": self.output, "position": self.position.to_dict(), "quantity": self.quantity}


@dataclass(frozen=True)
class ModeCriterion:
    """How modes are named (see :func:`build_rig`).

    The pitching ("rigid body") mode is the lowest mode with at least
    ``min_energy_share`` of its potential energy in the ``base_parts`` elements and the
    PD actuators' net springs (K_P - k_s); the tool bending mode is the lowest other
    mode with at least that share in the ``tool_parts`` elements' strain energy.
    """

    base_parts: tuple[str, ...]
    tool_parts: tuple[str, ...]
    min_energy_share: float = 0.5

    @classmethod
    def parse(cls, raw: Any, parts: Sequence[str]) -> ModeCriterion:
        """The criterion over the chain's ``parts`` (default: the first part is the base, the last the tool)."""
        mc = _obj(raw, "mode_criterion")
        _keys(mc, "mode_criterion", ["base_parts", "tool_parts", "min_energy_share"])
        groups: dict[str, tuple[str, ...]] = {}
        for key, default in (("base_parts", parts[0]), ("tool_parts", parts[-1])):
            group = mc.get(key, [default])
            if not isinstance(group, list | tuple) or not all(isinstance(g, str) for g in group):
                raise RigDescriptionError(f"mode_criterion.{key} must be a list of part names, got {group!r}",
                                          field=f"mode_criterion.{key}")
            groups[key] = tuple(group)
        for key, group in groups.items():
            for j, g in enumerate(group):
                if g not in parts:
                    raise RigDescriptionError(f"mode_criterion.{key}[{j}] {g!r} is not a part of the chain",
                                              field=f"mode_criterion.{key}[{j}]")
        share = _num(mc, "min_energy_share", "mode_criterion", positive=True, default=0.5)
        if share > 1:
            raise RigDescriptionError("mode_criterion.min_energy_share must be in (0, 1]",
                                      field="mode_criterion.min_energy_share")
        return cls(groups["base_parts"], groups["tool_parts"], share)

    def to_dict(self) -> dict[str, Any]:
        return {
            "base_parts": list(self.base_parts), "tool_parts": list(self.tool_parts),
            "min_energy_share": self.min_energy_share,
        }


@dataclass(frozen=True)
class RigDescription:
    """A validated rig: beam chain, support, damping, actuators and sensors (SI units).

    Build with :meth:`from_dict`; :meth:`to_dict` gives the JSON document back.
    """

    name: str
    description: str
    assumptions: tuple[str, ...]
    materials: tuple[Material, ...]
    segments: tuple[Segment, ...]
    support: Support
    damping: Damping
    actuators: tuple[Actuator, ...]
    sensors: tuple[Sensor, ...]
    mode_criterion: ModeCriterion

    # ------------------------------------------------------------------ parse
    @classmethod
    def from_dict(cls, doc: Any) -> RigDescription:
        """Validate a rig document.

        Raises
        ------
        RigDescriptionError
            With ``field`` the JSON path at fault (``"segments[3].length_m"``,
            ``"actuators[0].position.distance_m"``, ``"segments[2].material"``).
        """
        d = _obj(doc, "")
        _keys(d, "", ["name", "description", "assumptions", "units", "materials", "segments", "support",
                      "damping", "actuators", "sensors", "mode_criterion"])
        name, description, assumptions = _header(d)
        mats_raw = _obj(d.get("materials"), "materials")
        if not mats_raw:
            raise RigDescriptionError("materials needs at least one material", field="materials")
        materials = [Material.parse(mname, m) for mname, m in mats_raw.items()]
        mat_names = [m.name for m in materials]
        segments = [Segment.parse(s, i, mat_names) for i, s in enumerate(_list(d, "segments", "", min_len=1))]
        support = Support.parse(d.get("support", {"type": "clamped"}))
        damping = Damping.parse(d.get("damping", {"type": "rayleigh"}))
        n_nodes = sum(s.elements for s in segments) + 1
        total_length = sum(s.length_m for s in segments)

        def position(raw: Any, pp: str) -> Position:
            return Position.parse(raw, pp, n_nodes, total_length, support.type == "clamped")

        actuators = [Actuator.parse(a, i, position) for i, a in enumerate(_list(d, "actuators", ""))]
        _unique([a.input for a in actuators], "input name {!r} is used by two actuators", "actuators[{}].input")
        if not actuators:
            raise RigDescriptionError("a rig needs at least one actuator (an input)", field="actuators")
        sensors = [Sensor.parse(s, i, position) for i, s in enumerate(_list(d, "sensors", "", min_len=1))]
        _unique([s.output for s in sensors], "output name {!r} is used by two sensors", "sensors[{}].output")
        criterion = ModeCriterion.parse(d.get("mode_criterion", {}), [s.part for s in segments])
        return cls(name, description, tuple(assumptions), tuple(materials), tuple(segments), support, damping,
                   tuple(actuators), tuple(sensors), criterion)

    def n_states(self) -> int:
        """States of the closed loop :func:`build_rig` gives, counted without building it.

        Two per degree of freedom (2 per node, less the clamped base's two) and one per
        filtered derivative (``tau_D_s > 0``), eq. (5.9).
        """
        dofs = 2 * (sum(s.elements for s in self.segments) + 1) - (2 if self.support.type == "clamped" else 0)
        return 2 * dofs + sum(1 for a in self.actuators if a.tau_D_s > 0)

    def to_dict(self) -> dict[str, Any]:
        """The JSON document (SI) that :meth:`from_dict` reads back to an equal object."""
        return {
            "name": self.name, "description": self.description, "assumptions": list(self.assumptions),
            "units": dict(SI_UNITS),
            "materials": {m.name: m.to_dict() for m in self.materials},
            "segments": [s.to_dict() for s in self.segments],
            "support": self.support.to_dict(), "damping": self.damping.to_dict(),
            "actuators": [a.to_dict() for a in self.actuators],
            "sensors": [s.to_dict() for s in self.sensors],
            "mode_criterion": self.mode_criterion.to_dict(),
        }

    def material(self, name: str) -> Material:
        return next(m for m in self.materials if m.name == name)

    def chain(self) -> BeamChain:
        """The beam elements of the segments (eq. 5.1 inputs)."""
        return BeamChain.from_segments(
            [s.length_m for s in self.segments], [s.elements for s in self.segments],
            [self.material(s.material).E_Pa * s.section.second_moment for s in self.segments],
            [self.material(s.material).density_kg_per_m3 * s.section.area for s in self.segments],
        )


# --------------------------------------------------------------------------- parameter paths

_TOKEN = re.compile(r"([^.\[\]]+)|\[(\d+)\]")


def _parse_path(path: str) -> list[str | int]:
    if not isinstance(path, str) or not path:
        raise InvalidParameterError("a parameter path must be a non-empty string", field="parameters")
    tokens: list[str | int] = []
    pos = 0
    for m in _TOKEN.finditer(path):
        gap = path[pos:m.start()]
        if gap not in ("", "."):
            break
        tokens.append(m.group(1) if m.group(1) is not None else int(m.group(2)))
        pos = m.end()
    if pos != len(path):
        raise InvalidParameterError(f"parameter path {path!r} is malformed", field=path)
    return tokens


def get_parameter(desc: RigDescription, path: str) -> Any:
    """The value at a JSON path such as ``"actuators[0].kd_Ns_per_m"``.

    Raises
    ------
    InvalidParameterError
        When the path does not exist in the description (``field`` is the path).
    """
    node: Any = desc.to_dict()
    for tok in _parse_path(path):
        try:
            node = node[tok]
        except (KeyError, IndexError, TypeError):
            raise InvalidParameterError(f"parameter path {path!r} does not exist in the rig", field=path) from None
    return node


def with_parameters(desc: RigDescription, values: Mapping[str, Any]) -> RigDescription:
    """A copy of ``desc`` with the values at the given JSON paths replaced, re-validated.

    Parameters
    ----------
    desc
        The rig.
    values
        ``{"materials.steel.E_Pa": 2.0e11, "actuators[0].kd_Ns_per_m": 12.0}``; every path
        must already exist (this sets parameters, it does not add structure).

    Raises
    ------
    InvalidParameterError
        A path that does not exist (``field`` is the path); RigDescriptionError when the
        new value makes the rig invalid.
    """
    doc = copy.deepcopy(desc.to_dict())
    for path, value in values.items():
        tokens = _parse_path(path)
        node: Any = doc
        for tok in tokens[:-1]:
            try:
                node = node[tok]
            except (KeyError, IndexError, TypeError):
                raise InvalidParameterError(f"parameter path {path!r} does not exist in the rig", field=path) from None
        last = tokens[-1]
        ok = (isinstance(node, dict) and isinstance(last, str) and last in node) or (
            isinstance(node, list) and isinstance(last, int) and last < len(node))
        if not ok:
            raise InvalidParameterError(f"parameter path {path!r} does not exist in the rig", field=path)
        if isinstance(value, np.generic):
            value = value.item()
        node[last] = value
    return RigDescription.from_dict(doc)


# --------------------------------------------------------------------------- presets


def list_presets() -> list[dict[str, str]]:
    """The shipped presets: ``[{"name", "description"}]``."""
    out = []
    for entry in sorted(resources.files("app.presets").iterdir(), key=lambda p: p.name):
        if entry.name.endswith(".json"):
            doc = json.loads(entry.read_text())
            if isinstance(doc, dict) and "segments" in doc:
                out.append({"name": entry.name[:-5], "description": str(doc.get("description", ""))})
    return out


def load_preset(name: str) -> RigDescription:
    """A shipped rig preset by name (``"seed-rig"``).

    Raises
    ------
    InvalidParameterError
        For an unknown name, listing the known ones (``field="preset"``).
    """
    names = [p["name"] for p in list_presets()]
    if name not in names:
        raise InvalidParameterError(f"unknown rig preset {name!r}; presets: {names}", field="preset")
    doc = json.loads(resources.files("app.presets").joinpath(f"{name}.json").read_text())
    return RigDescription.from_dict(doc)


# --------------------------------------------------------------------------- the build


@dataclass(frozen=True)
class Mode:
    """One oscillatory closed-loop mode (a complex pole pair of A_nu, eq. 5.9).

    ``index`` is 1-based, in order of natural frequency. ``base_energy_share`` and
    ``tool_energy_share`` are the fractions of the mode's structural strain energy in
    the base-flexure and tool parts named by the rig's mode criterion.
    """

    index: int
    omega_n_rad_s: float
    zeta: float
    pole: complex
    kind: str
    base_energy_share: float
    tool_energy_share: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "index": self.index, "omega_n_rad_s": self.omega_n_rad_s, "zeta": self.zeta,
            "pole_real": self.pole.real, "pole_imag": self.pole.imag, "kind": self.kind,
            "base_energy_share": self.base_energy_share, "tool_energy_share": self.tool_energy_share,
        }


@dataclass(frozen=True)
class ModeShape:
    """Deflection and slope at every node for one mode, scaled to max |deflection| = 1."""

    index: int
    omega_n_rad_s: float
    positions_m: FloatArray
    deflection: FloatArray
    slope_per_m: FloatArray

    def to_dict(self) -> dict[str, Any]:
        return {
            "index": self.index, "omega_n_rad_s": self.omega_n_rad_s,
            "positions_m": self.positions_m.tolist(), "deflection": self.deflection.tolist(),
            "slope_per_m": self.slope_per_m.tolist(),
        }


@dataclass(frozen=True)
class RigModel:
    """The FE rig under local PD control (eq. 5.9), its modes and parts for analysis.

    Attributes
    ----------
    description
        The rig it was built from.
    model
        The closed loop, inputs named after the actuators' inputs (``u``, ``w``) and
        outputs after the sensors (``y_a``, ``y_t``, ``dy_a``, ``dy_t``); SI units.
    n_structural_states, n_controller_states
        2 x free DOFs, and one state per filtered PD loop (eq. 5.8).
    modes
        Oscillatory modes by natural frequency (:class:`Mode`).
    real_poles
        Real closed-loop eigenvalues (derivative filters, overdamped modes), 1/s.
    tool_mode_index
        ``Mode.index`` (1-based) of the tool bending mode, or None when no mode meets the
        criterion; ``pitching_mode_index`` likewise.
    kd_actuator, kd_base_Ns_per_m, A0, A1
        A(K_D) = A0 + K_D A1 exactly for the derivative gain of actuator ``kd_actuator``
        (0-based; None when it has no PD loop); ``model.A`` is A0 + kd_base A1.
    M, K, kept_dofs
        Mass and stiffness after the support (eq. 5.4), and the global DOFs they keep.
    eigenvalues, nodal_eigenvectors
        Eigenvalues of A and the nodal displacement part xi of each eigenvector.
    structural_omega_rad_s
        Undamped natural frequencies of the supported structure without actuators.
    """

    description: RigDescription
    model: StateSpace
    n_structural_states: int
    n_controller_states: int
    modes: tuple[Mode, ...]
    real_poles: FloatArray
    tool_mode_index: int | None
    pitching_mode_index: int | None
    kd_actuator: int | None
    kd_base_Ns_per_m: float | None
    A0: FloatArray
    A1: FloatArray
    M: FloatArray
    K: FloatArray
    kept_dofs: npt.NDArray[np.int64]
    eigenvalues: ComplexArray
    nodal_eigenvectors: ComplexArray = field(repr=False)
    chain: BeamChain = field(repr=False)
    mode_columns: tuple[int, ...] = field(repr=False, default=())
    structural_omega_rad_s: FloatArray = field(repr=False, default_factory=lambda: np.zeros(0))

    @property
    def natural_frequencies_rad_s(self) -> list[float]:
        return [m.omega_n_rad_s for m in self.modes]

    @property
    def damping_ratios(self) -> list[float]:
        return [m.zeta for m in self.modes]

    @property
    def tool_mode(self) -> Mode | None:
        return None if self.tool_mode_index is None else self.modes[self.tool_mode_index - 1]

    def kd_affine(self) -> tuple[FloatArray, FloatArray]:
        """(A0, A1) with A(K_D) = A0 + K_D A1 for actuator ``kd_actuator`` (eqs. 5.7-5.9).

        Raises
        ------
        InvalidParameterError
            When the rig's first actuator has no PD loop.
        """
        if self.kd_actuator is None:
            raise InvalidParameterError("the first actuator has no PD loop, so K_D is not a parameter",
                                        field="actuators[0].controller")
        return self.A0, self.A1

    def with_kd(self, kd_Ns_per_m: float) -> StateSpace:
        """The closed loop with actuator ``kd_actuator``'s K_D replaced (eq. 5.9)."""
        A0, A1 = self.kd_affine()
        m = self.model
        return StateSpace.from_arrays(A0 + kd_Ns_per_m * A1, m.B, m.C, m.D, m.inputs, m.outputs, m.units, m.states)

    def frequency_response(self, omega_rad_s: npt.ArrayLike, outputs: Sequence[str] | None = None,
                           inputs: Sequence[str] | None = None) -> ComplexArray:
        """G_FE(j omega) of eq. (5.10) through the engine's fast frequency response."""
        return frequency_response(self.model, omega_rad_s, outputs=outputs, inputs=inputs)

    def mode_shapes(self, count: int = 3) -> list[ModeShape]:
        """Deflection and slope along the chain for the first ``count`` modes (Fig. 5.5)."""
        if count < 1:
            raise InvalidParameterError("count must be at least 1", field="count")
        out = []
        for mode, col in zip(self.modes[:count], self.mode_columns[:count], strict=False):
            xi = self._full_nodal(self.nodal_eigenvectors[:, col])
            v, th = xi[0::2], xi[1::2]
            k = int(np.argmax(np.abs(v)))
            scale = v[k] if abs(v[k]) > 0 else 1.0
            out.append(ModeShape(mode.index, mode.omega_n_rad_s, self.chain.node_positions_m,
                                 np.real(v / scale), np.real(th / scale)))
        return out

    def _full_nodal(self, vec: ComplexArray) -> ComplexArray:
        xi = np.zeros(self.chain.n_dofs, dtype=np.complex128)
        xi[self.kept_dofs] = vec[: self.kept_dofs.size]
        return xi

    def summary(self) -> dict[str, Any]:
        """The build endpoint's answer (without the stored model id)."""
        return {
            "n_states": self.model.n_states,
            "n_structural_states": self.n_structural_states,
            "n_controller_states": self.n_controller_states,
            "natural_frequencies_rad_s": self.natural_frequencies_rad_s,
            "damping_ratios": self.damping_ratios,
            "modes": [m.to_dict() for m in self.modes],
            "real_poles_per_s": self.real_poles.tolist(),
            "pitching_mode_index": self.pitching_mode_index,
            "tool_mode_index": self.tool_mode_index,
            "kd_base_Ns_per_m": self.kd_base_Ns_per_m,
        }


def _shape(chain: BeamChain, pos: Position) -> FloatArray:
    if pos.node is not None:
        c = np.zeros(chain.n_dofs)
        c[2 * (pos.node - 1)] = 1.0
        return c
    assert pos.distance_m is not None
    return chain.shape_vector(pos.distance_m)


def build_rig(desc: RigDescription, coordinates: str = "modal") -> RigModel:
    """The closed-loop model of a rig under local PD control, with its modes.

    Steps (section 5.2, a-e): element matrices (5.1) assembled (5.2, 5.3); the clamped
    node removed or base springs added, damping C (5.4); negative stiffness K_s at every
    PD-controlled actuator (5.5); state space with v = [xi; xi_dot] (5.6); each filtered
    PD loop as one state (5.7, 5.8); the closed loop (5.9).

    Modes are the complex eigenvalue pairs of A_nu by natural frequency. For each mode the
    eigenvector's nodal part xi gives element strain energies 1/2 xi_e^H K_e xi_e; the
    shares in the criterion's base and tool parts name the pitching and tool bending
    modes (:class:`ModeCriterion`).

    Parameters
    ----------
    desc
        The rig.
    coordinates
        ``"modal"`` (default): states z = [Omega eta; d eta/dt] in the undamped
        structure's mass-normalised modal coordinates (xi = Phi eta), plus the filter
        states. This is a similarity transform of eq. (5.6)'s v = [xi; d xi/dt], with the
        same eigenvalues and transfer functions, but nearly normal: with eigenvalues
        spanning 1e2..1e8 rad/s, the nodal form's lowest eigenvalues are defined only to
        ~1e-5 relative in double precision (see docs/rig.md). ``"nodal"``: eq. (5.6) literally.

    Raises
    ------
    InvalidParameterError
        When the structure has no stiffness against rigid motion or the mass matrix is
        not positive definite.
    """
    chain = desc.chain()
    M, K, kept = _supported_matrices(desc, chain)
    omega, Phi = _undamped_modes(M, K)
    coords = _structural_coordinates(coordinates, M, K, Phi, omega, _modal_damping(desc, omega), kept)
    n_s = coords.A.shape[0]
    shape = {id(p): _shape(chain, p)[kept] for p in
             [a.position for a in desc.actuators] + [s.position for s in desc.sensors]}
    c_act = [shape[id(a.position)] for a in desc.actuators]
    filtered = [i for i, a in enumerate(desc.actuators) if a.tau_D_s > 0]
    base, kd_terms = _pd_loops(desc, coords, c_act, filtered)
    n = base.shape[0]

    kd_act = 0 if desc.actuators[0].controller == "pd" else None
    A0 = base.copy()
    for i, (a, term) in enumerate(zip(desc.actuators, kd_terms, strict=True)):
        if i != kd_act:
            A0 += a.kd_Ns_per_m * term
    A1 = kd_terms[0] if kd_act is not None else np.zeros((n, n))
    kd0 = desc.actuators[0].kd_Ns_per_m if kd_act is not None else None
    A = A0 + (kd0 or 0.0) * A1

    B = np.zeros((n, len(desc.actuators)))
    for i, c in enumerate(c_act):
        B[:n_s, i] = coords.force_col(c)
    C = np.zeros((len(desc.sensors), n))
    for r, s in enumerate(desc.sensors):
        c = shape[id(s.position)]
        C[r, :n_s] = coords.disp_row(c) if s.quantity == "displacement" else coords.vel_row(c)
    states = coords.names + [f"x_pd_{desc.actuators[i].input}" for i in filtered]
    model = StateSpace.from_arrays(A, B, C, None, [a.input for a in desc.actuators],
                                   [s.output for s in desc.sensors], SI_UNITS, states)

    lam, V = np.linalg.eig(A)
    to_xi_full = np.zeros((M.shape[0], n))
    to_xi_full[:, :n_s] = coords.to_xi
    springs = [(a.kp_N_per_m - a.ks_N_per_m, c) for a, c in zip(desc.actuators, c_act, strict=True)
               if a.controller == "pd"]
    modes, cols, real = _classify(desc, chain, kept, lam, to_xi_full @ V, springs)
    pitch = next((m.index for m in modes if m.kind == "pitching"), None)
    tool = next((m.index for m in modes if m.kind == "tool_bending"), None)
    return RigModel(desc, model, n_s, len(filtered), tuple(modes), real, tool, pitch, kd_act, kd0, A0, A1,
                    M, K, kept, lam, to_xi_full @ V, chain, tuple(cols), omega)


def _supported_matrices(desc: RigDescription, chain: BeamChain,
                        ) -> tuple[FloatArray, FloatArray, npt.NDArray[np.int64]]:
    """M and K of the supported structure (eqs. 5.2, 5.3): the clamped node removed, or base springs added."""
    Ms, Ks = chain.assemble()
    if desc.support.type == "clamped":
        return reduce_dofs(Ms, Ks, [0, 1])
    M, K, kept = reduce_dofs(Ms, Ks, [])
    K[0, 0] += desc.support.k_translational_N_per_m
    K[1, 1] += desc.support.k_rotational_Nm_per_rad
    return M, K, kept


def _undamped_modes(M: FloatArray, K: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Natural frequencies (rad/s, ascending) and mass-normalised mode shapes Phi of (K, M)."""
    # from the flexibility form M psi = mu K psi (mu = 1/omega^2): the low modes are then the
    # *largest* eigenvalues and keep full relative accuracy, which eigh(K, M) loses when
    # omega spans 1e1..1e8 rad/s as in the seed rig
    try:
        mu, Psi = scipy.linalg.eigh(M, K)
    except np.linalg.LinAlgError:
        raise InvalidParameterError(
            "the structure is not held against rigid motion (stiffness matrix not positive definite); "
            "clamp the base or give both base springs", field="support") from None
    if not np.all(mu > 0):
        raise InvalidParameterError("the mass matrix is not positive definite", field="segments")
    order = np.argsort(-mu)
    mu, Psi = mu[order], Psi[:, order]
    return 1.0 / np.sqrt(mu), Psi / np.sqrt(mu)[None, :]  # Phi^T M Phi = I, Phi^T K Phi = diag(omega^2)


def _modal_damping(desc: RigDescription, omega: FloatArray) -> FloatArray:
    """2 zeta_r omega_r of each undamped mode (eq. 5.4): Rayleigh alpha + beta omega^2, or modal ratios."""
    if desc.damping.type == "rayleigh":
        return np.asarray(desc.damping.alpha_per_s + desc.damping.beta_s * omega**2, dtype=np.float64)
    nq = omega.size
    zeta = np.full(nq, desc.damping.other_zeta)
    for mode, z in desc.damping.modes:
        if mode > nq:
            raise InvalidParameterError(f"damping mode {mode} does not exist; the structure has {nq} modes",
                                        field="damping.modes")
        zeta[mode - 1] = z
    return np.asarray(2.0 * zeta * omega, dtype=np.float64)


@dataclass(frozen=True)
class _Coordinates:
    """The structure's state space (eq. 5.6) in chosen coordinates, and how points map into it.

    ``disp_row(c)``/``vel_row(c)`` are the output rows of the displacement/velocity c xi of
    a point, ``force_col(c)`` the input column of a point force c^T f, ``to_xi`` maps
    structural states to nodal displacements.
    """

    A: FloatArray
    to_xi: FloatArray
    names: list[str]
    disp_row: Callable[[FloatArray], FloatArray]
    vel_row: Callable[[FloatArray], FloatArray]
    force_col: Callable[[FloatArray], FloatArray]


def _structural_coordinates(coordinates: str, M: FloatArray, K: FloatArray, Phi: FloatArray, omega: FloatArray,
                            modal_c: FloatArray, kept: npt.NDArray[np.int64]) -> _Coordinates:
    """Eq. (5.6) in modal (z = [Omega eta; d eta/dt], xi = Phi eta) or nodal (v = [xi; d xi/dt]) coordinates."""
    nq = M.shape[0]
    n_s = 2 * nq
    zeros = np.zeros(nq)
    A_s = np.zeros((n_s, n_s))
    to_xi = np.zeros((nq, n_s))
    if coordinates == "modal":
        # a similarity transform of eq. (5.6), nearly normal (see build_rig)
        A_s[:nq, nq:] = np.diag(omega)
        A_s[nq:, :nq] = -np.diag(omega)
        A_s[nq:, nq:] = -np.diag(modal_c)
        to_xi[:, :nq] = Phi / omega[None, :]
        return _Coordinates(
            A_s, to_xi, [f"omega_eta_{r + 1}" for r in range(nq)] + [f"deta_{r + 1}" for r in range(nq)],
            lambda c: np.concatenate([(c @ Phi) / omega, zeros]),
            lambda c: np.concatenate([zeros, c @ Phi]),
            lambda c: np.concatenate([zeros, Phi.T @ c]),
        )
    if coordinates == "nodal":
        Cd = M @ Phi @ np.diag(modal_c) @ Phi.T @ M  # = alpha M + beta K for Rayleigh
        L = scipy.linalg.cho_factor(M)
        A_s[:nq, nq:] = np.eye(nq)
        A_s[nq:, :nq] = -scipy.linalg.cho_solve(L, K)
        A_s[nq:, nq:] = -scipy.linalg.cho_solve(L, 0.5 * (Cd + Cd.T))
        to_xi[:, :nq] = np.eye(nq)
        names = [f"{'v' if d % 2 == 0 else 'theta'}_{d // 2 + 1}" for d in kept]
        return _Coordinates(
            A_s, to_xi, names + [f"d{nm}" for nm in names],
            lambda c: np.concatenate([c, zeros]),
            lambda c: np.concatenate([zeros, c]),
            lambda c: np.concatenate([zeros, scipy.linalg.cho_solve(L, c)]),
        )
    raise InvalidParameterError("coordinates must be 'modal' or 'nodal'", field="coordinates")


def _pd_loops(desc: RigDescription, coords: _Coordinates, c_act: Sequence[FloatArray], filtered: Sequence[int],
              ) -> tuple[FloatArray, list[FloatArray]]:
    """The loop without K_D (structure, negative stiffness, K_P, filter states) and each actuator's K_D term.

    Eqs. (5.5), (5.7), (5.8): the closed loop is ``base + sum_i K_D,i term_i``; a filtered
    derivative adds the state x' = -x / tau_D + y.
    """
    n_s = coords.A.shape[0]
    n = n_s + len(filtered)
    base = np.zeros((n, n))
    base[:n_s, :n_s] = coords.A
    kd_terms: list[FloatArray] = []
    for i, (a, c) in enumerate(zip(desc.actuators, c_act, strict=True)):
        f, yd, yv = coords.force_col(c), coords.disp_row(c), coords.vel_row(c)
        term = np.zeros((n, n))
        if i in filtered:
            j = n_s + filtered.index(i)
            base[j, j] = -1.0 / a.tau_D_s  # A_PD
            base[j, :n_s] = yd  # B_PD C_a
        if a.controller == "pd":
            # eq. (5.5): +k_s y; eq. (5.8): D_PD = -(K_P + K_D/tau), C_PD = K_D/tau^2
            base[:n_s, :n_s] += (a.ks_N_per_m - a.kp_N_per_m) * np.outer(f, yd)
            if i in filtered:
                j = n_s + filtered.index(i)
                term[:n_s, :n_s] = -np.outer(f, yd) / a.tau_D_s
                term[:n_s, j] = f / a.tau_D_s**2
            else:
                term[:n_s, :n_s] = -np.outer(f, yv)
        kd_terms.append(term)
    return base, kd_terms


def _classify(desc: RigDescription, chain: BeamChain, kept: npt.NDArray[np.int64], lam: ComplexArray,
              V: ComplexArray, springs: Sequence[tuple[float, FloatArray]],
              ) -> tuple[list[Mode], list[int], FloatArray]:
    """Name the modes by their potential-energy distribution (see :class:`ModeCriterion`).

    The potential energy of a mode is the elements' strain energy plus the energy in the
    PD actuators' net static springs 1/2 (K_P - k_s) |y|^2: in the pitching mode the
    spindle swings as a rigid body on the base flexure and the actuator spring, so the
    spring energy is counted with the base parts.
    """
    scale = max(float(np.max(np.abs(lam))), 1.0)
    osc = np.flatnonzero(lam.imag > 1e-9 * scale)
    real = np.sort(lam[np.abs(lam.imag) <= 1e-9 * scale].real)
    osc = osc[np.argsort(np.abs(lam[osc]), kind="stable")]
    parts = np.array([desc.segments[s].part for s in chain.segment_of_element])
    base_mask = np.isin(parts, desc.mode_criterion.base_parts)
    tool_mask = np.isin(parts, desc.mode_criterion.tool_parts)
    share_min = desc.mode_criterion.min_energy_share
    modes: list[Mode] = []
    have_pitch = have_tool = False
    xi_all = np.zeros((chain.n_dofs, osc.size), dtype=np.complex128)
    xi_all[kept, :] = V[:, osc]
    energies = chain.element_strain_energy(xi_all)  # (n_elements, n_modes)
    for k, col in enumerate(osc):
        energy = energies[:, k]
        spring = sum(0.5 * kk * abs(complex(c @ V[:, col])) ** 2 for kk, c in springs)
        total = float(np.sum(energy)) + spring
        sb = float((np.sum(energy[base_mask]) + spring) / total) if total > 0 else 0.0
        st = float(np.sum(energy[tool_mask]) / total) if total > 0 else 0.0
        kind = "other"
        if not have_pitch and sb >= share_min:
            kind, have_pitch = "pitching", True
        elif not have_tool and st >= share_min:
            kind, have_tool = "tool_bending", True
        p = complex(lam[col])
        wn = abs(p)
        modes.append(Mode(k + 1, float(wn), float(-p.real / wn), p, kind, sb, st))
    return modes, [int(c) for c in osc], real
