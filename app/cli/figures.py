"""Figures of the CLI verbs (``--plot FILE``): matplotlib, non-interactive, for reports.

Every figure is built on a bare :class:`matplotlib.figure.Figure` (no pyplot, no global
state, no display: the Agg/SVG/PDF canvases write the file), with axis labels in units
and traces told apart by line style and marker as well as by grey level, so a
greyscale print stays readable. The format follows the file's extension: ``.svg``,
``.png`` or ``.pdf``.

Each data trace carries a ``gid`` starting with ``trace`` (an ``id`` in the SVG), so a
test or a report tool can count and find them: :func:`trace_count`.
"""

from __future__ import annotations

import argparse
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from app.cli.common import CliError

if TYPE_CHECKING:  # matplotlib is imported when a figure is drawn, not when the CLI starts
    from matplotlib.figure import Figure

    from app.engine.core.fdata import FrequencyData

FORMATS = (".svg", ".png", ".pdf")
#: Line styles, markers and grey levels cycled together (distinct without colour).
_STYLES = ["-", "--", ":", "-."]
_MARKERS = ["", "o", "s", "^", "v", "D", "x", "+"]
_GREYS = ["0.0", "0.45", "0.25", "0.6", "0.1", "0.35"]


def add_plot_flag(parser: argparse.ArgumentParser) -> None:
    """``--plot FILE`` (.svg, .png or .pdf)."""
    parser.add_argument("--plot", metavar="FILE", help="also draw the result into FILE (.svg, .png or .pdf)")


def check_path(path: str) -> str:
    """The format (extension) of ``path``, or CliError naming the ones accepted."""
    ext = Path(path).suffix.lower()
    if ext not in FORMATS:
        raise CliError(f"--plot {path}: the file must end in {', '.join(FORMATS)} (the format follows the extension)")
    return ext[1:]


def save(fig: Figure, path: str) -> None:
    """Write ``fig`` in the format of ``path``'s extension."""
    fmt = check_path(path)
    try:
        fig.savefig(path, format=fmt, bbox_inches="tight", metadata=_metadata(fmt))
    except OSError as exc:
        raise CliError(f"--plot {path}: {exc.strerror}") from None


def _metadata(fmt: str) -> dict[str, Any] | None:
    # reproducible files: no creation date in SVG/PDF
    if fmt == "svg":
        return {"Date": None}
    if fmt == "pdf":
        return {"CreationDate": None}
    return None


def trace_count(fig: Figure) -> int:
    """Number of data traces (artists whose gid starts with ``trace``)."""
    return sum(1 for a in fig.findobj() if str(a.get_gid() or "").startswith("trace"))


def _gid(kind: str, label: str, k: int) -> str:
    return f"trace-{kind}-{k}-" + re.sub(r"[^A-Za-z0-9_.-]+", "_", label)


def _style(k: int) -> dict[str, Any]:
    return {"linestyle": _STYLES[k % len(_STYLES)], "marker": _MARKERS[k % len(_MARKERS)],
            "color": _GREYS[k % len(_GREYS)], "markevery": 0.1, "markersize": 4, "linewidth": 1.2}


def _figure(rows: int = 1, height: float = 3.2) -> tuple[Figure, Any]:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.0, height * rows), layout="constrained")
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    return fig, axes


def bode(result: Mapping[str, Any], units: Mapping[str, str], measured: Sequence[FrequencyData] = ()) -> Figure:
    """Bode magnitude and phase of a frequency-response answer, with measured channels overlaid.

    Parameters
    ----------
    result
        ``frequency.response(...).to_dict()``: ``omega_rad_s`` and ``channels``.
    units
        The model's units (for the magnitude label).
    measured
        Measurement sets; the channels they share with ``result`` are drawn as points.
    """
    fig, (mag, ph) = _figure(2)
    w = np.asarray(result["omega_rad_s"])
    k = 0
    for ch in result["channels"]:
        g = np.asarray(ch["real"]) + 1j * np.asarray(ch["imag"])
        label = f"{ch['output']}/{ch['input']}"
        mag.loglog(w, np.abs(g), label=f"{label} model", gid=_gid("mag", label, k), **_style(k))
        ph.semilogx(w, np.degrees(np.unwrap(np.angle(g))), gid=_gid("phase", label, k), **_style(k))
        k += 1
        for fd in measured:
            if (ch["output"], ch["input"]) not in fd.channels:
                continue
            j = fd.channel_index(ch["output"], ch["input"])
            lvl = "" if fd.excitation_level is None else f" level {fd.excitation_level:g}"
            st = {**_style(k), "linestyle": "none", "marker": _MARKERS[1 + k % (len(_MARKERS) - 1)], "markevery": 1,
                  "markersize": 3}
            mag.loglog(fd.omega_rad_s, np.abs(fd.response[j]), label=f"{label} measured{lvl}",
                       gid=_gid("mag", label + "-measured", k), **st)
            ph.semilogx(fd.omega_rad_s, np.degrees(np.unwrap(np.angle(fd.response[j]))),
                        gid=_gid("phase", label + "-measured", k), **st)
            k += 1
    mag.set_ylabel(f"|G| ({units.get('length', 'm')}/{units.get('force', 'N')})")
    ph.set_ylabel("phase (deg)")
    ph.set_xlabel("omega (rad/s)")
    for ax in (mag, ph):
        ax.grid(True, which="both", color="0.85", linewidth=0.5)
    mag.legend(fontsize=7)
    mag.set_title("frequency response")
    return fig


def root_locus(result: Mapping[str, Any], title: str = "root locus") -> Figure:
    """Branches (one trace each), open-loop poles (x) and zeros (o), with the branch labels."""
    fig, (ax,) = _figure(1, 5.0)
    for k, b in enumerate(result["branches"]):
        label = b.get("label") or f"branch {k + 1}"
        st = {**_style(k), "marker": "", "linewidth": 1.0}
        ax.plot(b["real"], b["imag"], gid=_gid("branch", label, k), label=b.get("label") or None, **st)
        if b.get("label"):
            ax.annotate(b["label"], (b["real"][-1], b["imag"][-1]), fontsize=7, xytext=(3, 3),
                        textcoords="offset points")
    ol = result.get("open_loop_poles") or []
    if ol:
        ax.plot([p["real"] for p in ol], [p["imag"] for p in ol], "x", color="0.0", markersize=7,
                label="open-loop poles", gid="trace-poles")
    zs = result.get("zeros") or []
    if zs:
        ax.plot([z["real"] for z in zs], [z["imag"] for z in zs], "o", mfc="none", color="0.3", markersize=6,
                label="zeros", gid="trace-zeros")
    gain = result.get("gain_name") or "gain"
    g = result.get("gains") or [0.0]
    ax.set_title(f"{title}: {gain} from {g[0]:g} to {g[-1]:g}")
    ax.set_xlabel("Re s (1/s)")
    ax.set_ylabel("Im s (rad/s)")
    ax.axvline(0.0, color="0.6", linewidth=0.6)
    ax.grid(True, color="0.88", linewidth=0.5)
    ax.legend(fontsize=7)
    return fig


def _lobe_axes(ax: Any, data: Mapping[str, Any], unit: str, b_max: float | None, what: str) -> None:
    for k, lobe in enumerate(data["lobes"]):
        ax.plot(lobe["spindle_speed_rpm"], lobe["b_lim"], color="0.55", linewidth=0.8,
                linestyle=_STYLES[k % 2], gid=_gid("lobe", f"k{lobe.get('k', k)}", k))
    env = data.get("envelope")
    if env:
        b = np.array([np.nan if v is None else v for v in env["b_lim"]], dtype=float)
        ax.plot(env["spindle_speed_rpm"], b, color="0.0", linewidth=1.8, label="envelope", gid="trace-envelope")
    asym = data.get("asymptote")
    if asym is not None:
        ax.axhline(asym, color="0.2", linestyle="--", linewidth=1.0, label=f"asymptote {asym:.4g} {unit}",
                   gid="trace-asymptote")
    ax.set_ylabel(f"b_lim ({unit})")
    ax.set_title(what + (f" (b_max {b_max:.4g})" if b_max is not None else ""))
    ax.grid(True, color="0.88", linewidth=0.5)
    ax.legend(fontsize=7)
    lims = [v for lobe in data["lobes"] for v in lobe["b_lim"] if v is not None and np.isfinite(v)]
    if asym is not None and lims:
        ax.set_ylim(0.0, min(max(lims), 6.0 * asym))


def lobes(result: Mapping[str, Any]) -> Figure:
    """Turning lobes, envelope and b_max asymptote; the milling lobes below when computed."""
    milling = result.get("milling")
    fig, axes = _figure(2 if milling else 1)
    _lobe_axes(axes[0], result, result.get("b_lim_unit", ""), result.get("b_max"), "turning lobes")
    if milling:
        _lobe_axes(axes[1], milling, milling.get("b_lim_unit", ""), None,
                   f"milling lobes ({milling.get('teeth', '?')} teeth)")
    axes[-1].set_xlabel("spindle speed (rev/min)")
    return fig


def fit(result: Mapping[str, Any], units: Mapping[str, str], title: str = "data and models") -> Figure:
    """Measured vs model magnitude per channel and the residual |G_data - G_model| (a compare answer)."""
    ov = result["overlay"]
    w = np.asarray(ov["omega_rad_s"])
    fig, (mag, res) = _figure(2)
    k = 0
    for ch in ov["channels"]:
        label = f"{ch['output']}/{ch['input']}"
        md = ch["measured"]
        gd = np.asarray(md["magnitude"]) * np.exp(1j * np.radians(md["phase_deg"]))
        mag.loglog(w, np.abs(gd), linestyle="none", marker="o", markersize=2.5, color="0.0",
                   label=f"{label} measured", gid=_gid("data", label, k))
        k += 1
        for m in ch["models"]:
            gm = np.asarray(m["magnitude"]) * np.exp(1j * np.radians(m["phase_deg"]))
            mag.loglog(w, np.abs(gm), label=f"{label} {m['name']}", gid=_gid("model", f"{label}-{m['name']}", k),
                       **{**_style(k), "marker": ""})
            res.loglog(w, np.maximum(np.abs(gd - gm), 1e-300), label=f"{label} {m['name']}",
                       gid=_gid("residual", f"{label}-{m['name']}", k), **{**_style(k), "marker": ""})
            k += 1
    unit = f"{units.get('length', 'm')}/{units.get('force', 'N')}"
    mag.set_ylabel(f"|G| ({unit})")
    res.set_ylabel(f"|G_data - G_model| ({unit})")
    res.set_xlabel("omega (rad/s)")
    mag.set_title(title)
    for ax in (mag, res):
        ax.grid(True, which="both", color="0.88", linewidth=0.5)
        ax.legend(fontsize=7)
    return fig


def residuals(rows: Sequence[tuple[str, np.ndarray, np.ndarray, np.ndarray | None]],
              units: Mapping[str, str]) -> Figure:
    """Diagnosis: |residual| before and after the named effects, one axis per channel.

    ``rows`` are ``(channel label, omega_rad_s, residual before, residual after or None)``.
    """
    fig, axes = _figure(max(len(rows), 1), 2.4)
    unit = f"{units.get('length', 'm')}/{units.get('force', 'N')}"
    for k, (ax, (label, w, before, after)) in enumerate(zip(axes, rows, strict=False)):
        ax.loglog(w, np.maximum(np.abs(before), 1e-300), color="0.0", linewidth=1.2, label="before",
                  gid=_gid("before", label, k))
        if after is not None:
            ax.loglog(w, np.maximum(np.abs(after), 1e-300), color="0.5", linestyle="--", linewidth=1.2,
                      label="after", gid=_gid("after", label, k))
        ax.set_ylabel(f"|r| {label}\n({unit})", fontsize=8)
        ax.grid(True, which="both", color="0.88", linewidth=0.5)
        ax.legend(fontsize=7)
    axes[0].set_title("diagnosis: residual G_measured - G_model before and after the effects")
    axes[-1].set_xlabel("omega (rad/s)")
    return fig


def identify_figure(fd: FrequencyData, result: Mapping[str, Any], args: argparse.Namespace) -> Figure:
    """``identify --plot``: the data and the identified model on the channels and band it was fitted on."""
    from app.engine.core.statespace import StateSpace
    from app.engine.identification.compare import compare

    model = StateSpace.from_dict(result["model"])
    cmp = compare(fd, [model], names=[f"order {result['fit']['order']}"], outputs=args.outputs, inputs=args.inputs,
                  omega_min_rad_s=args.omega_min, omega_max_rad_s=args.omega_max)
    return fit(cmp.to_dict(), fd.units, "identification: data and model")


def diagnosis_figure(model: Any, result: Mapping[str, Any], fds: Sequence[FrequencyData]) -> Figure:
    """``diagnose --plot``: per shared channel, the residual of the model and of the augmented model
    (first excitation level), both evaluated in the measurement's units."""
    from app.engine.core.frequency import frequency_response
    from app.engine.core.statespace import StateSpace, response_unit_factor

    fd = fds[0]
    aug = StateSpace.from_dict(result["augmented_model"]) if result.get("augmented_model") else None
    rows = []
    for o, i in fd.channels:
        if o not in model.outputs or i not in model.inputs:
            continue
        j = fd.channel_index(o, i)

        def resp(sys: Any, o: str = o, i: str = i) -> np.ndarray:
            g = frequency_response(sys, fd.omega_rad_s, outputs=[o], inputs=[i])[0, 0]
            return np.asarray(g * response_unit_factor(sys.units, fd.units))

        before = fd.response[j] - resp(model)
        after = fd.response[j] - resp(aug) if aug is not None and o in aug.outputs and i in aug.inputs else None
        rows.append((f"{o}/{i}", fd.omega_rad_s, before, after))
    return residuals(rows, fd.units)


def robust_histogram(result: Mapping[str, Any]) -> Figure:
    """``robust-bmax --plot``: the histogram of b_max over the samples, the nominal b_max and P5/P50/P95."""
    fig, (ax,) = _figure(1, 3.6)
    b = result["b_max"]
    h = result["histogram"]
    ax.stairs(h["counts"], h["edges"], fill=True, color="0.75", edgecolor="0.2", label="samples",
              gid="trace-histogram")
    ax.axvline(result["nominal_b_max"], color="0.0", linewidth=1.5, label=f"nominal {result['nominal_b_max']:.4g}",
               gid="trace-nominal")
    for k, q in enumerate(("5", "50", "95")):
        if q in b["percentiles"]:
            ax.axvline(b["percentiles"][q], color="0.35", linestyle=_STYLES[1 + k % 3], linewidth=1.0,
                       label=f"P{q} {b['percentiles'][q]:.4g}", gid=f"trace-P{q}")
    if result.get("depth_limit") is not None:
        ax.axvline(result["depth_limit"], color="0.5", linestyle="-.", linewidth=1.0,
                   label=f"limit {result['depth_limit']:g}", gid="trace-limit")
    ax.set_xlabel(f"b_max ({b['unit']})")
    ax.set_ylabel("samples")
    ax.set_title(f"b_max over {result['samples']} samples ({result['sampling']}, seed {result['seed']})")
    ax.grid(True, color="0.88", linewidth=0.5)
    ax.legend(fontsize=7)
    return fig
