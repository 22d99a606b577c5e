"""What a calibration writes: the calibrated robot file, the JSON report and the figures.

The robot file is the starting robot in the general schema (:meth:`RobotConfig.to_dict`) with only
the fitted keys changed, headed by a comment block of the fit's figures; reading it back gives the
fitted robot (same fingerprint). The figures: residuals before / after per axis (mm, fit and
held-out samples) and each parameter's change with its standard error in resolutions.
"""

from __future__ import annotations

import datetime as _dt
from pathlib import Path

import numpy as np

from pcr_core.calibration import CalibrationResult, describe_direction


def _fmt(v, unit=""):
    return "-" if v is None else f"{v:.6g}{(' ' + unit) if unit else ''}"


def comment_block(result: CalibrationResult, recordings=(), loss: str = "") -> list[str]:
    """The robot file's header lines (without the ``#``)."""
    r = result
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    lines = [
        f"calibrated by pcr calibrate fit, {stamp}",
        f"recordings: {', '.join(str(p) for p in recordings) or '-'}",
        f"samples: {r.samples_used} used ({r.n_fit} fitted, {r.n_holdout} held out by time), "
        f"{r.samples_dropped} dropped {r.dropped or ''}".rstrip(),
        f"pose rows: position{' + orientation' if r.orientation else ''}; loss {loss or '-'}; "
        f"residual scale {r.residual_scale_mm:.4g} mm"
        + (f" (orientation {r.orientation_scale_mm:.4g} mm at the rim)" if r.orientation_scale_mm else "")
        + f"; fit {r.fit_time_s:.1f} s",
        f"fit RMS 3D position error: {_fmt(r.fit_rms_mm[0], 'mm')} -> {_fmt(r.fit_rms_mm[1], 'mm')}",
    ]
    if r.validation_mm is not None:
        lines.append(
            f"held-out RMS 3D position error: {_fmt(r.validation_mm[0], 'mm')} -> "
            f"{_fmt(r.validation_mm[1], 'mm')}"
        )
    lines.append("parameter: start -> written (standard error)")
    for p in r.params:
        std = r.std[p.name]
        tag = (
            ""
            if std is not None
            else "   NOT IDENTIFIABLE from this recording (the least-squares value, not resolved)"
        )
        lines.append(
            f"  {p.name}: {_fmt(r.start_values[p.name], p.unit)} -> {_fmt(r.fitted_values[p.name], p.unit)}"
            f" ({_fmt(std, p.unit)}){tag}"
        )
    by_name = {p.name: p for p in r.params}
    for d in r.weak_directions:
        lines.append(
            f"weak direction (singular value {d['singular_value']:.3g}): {describe_direction(d, by_name)}"
        )
    return lines


def robot_file_text(result: CalibrationResult, recordings=(), loss: str = "") -> str:
    """The calibrated robot file (YAML with the comment block)."""
    import yaml

    head = "".join(f"# {line}\n" for line in comment_block(result, recordings, loss))
    body = yaml.safe_dump(result.config.to_dict(), sort_keys=False, default_flow_style=None)
    return head + body


def write_robot_file(path, result: CalibrationResult, recordings=(), loss: str = "") -> Path:
    from pcr_core.cli.common import write_atomically

    text = robot_file_text(result, recordings, loss)
    return write_atomically(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def plot_residuals(result: CalibrationResult, path) -> Path:
    """Position residuals (model - measured, mm) per axis before / after, fit and held-out samples."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sets = [(k, v) for k, v in result.residuals.items() if len(v["before"])]
    fig, axes = plt.subplots(len(sets), 3, figsize=(12, 3.2 * len(sets)), squeeze=False)
    for row, (name, e) in enumerate(sets):
        for a, axis in enumerate("xyz"):
            ax = axes[row, a]
            ax.plot(e["before"][:, a], ".", ms=3, color="tab:red", label="before (starting robot)")
            ax.plot(e["after"][:, a], ".", ms=3, color="tab:blue", label="after (calibrated)")
            ax.axhline(0.0, color="k", lw=0.5)
            ax.set_title(f"{name} samples: {axis}")
            ax.set_xlabel("sample (time order)")
            ax.set_ylabel("model - measured (mm)")
            if row == 0 and a == 0:
                ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_confidence(result: CalibrationResult, path) -> Path:
    """Each parameter's change from the start and its standard error, in resolutions (the change the
    calibration should resolve); not identifiable parameters marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [p.name for p in result.params]
    change = [(result.fitted_values[p.name] - result.start_values[p.name]) / p.scale for p in result.params]
    err = [0.0 if result.std[p.name] is None else result.std[p.name] / p.scale for p in result.params]
    colors = ["tab:gray" if result.std[n] is None else "tab:blue" for n in names]
    fig, ax = plt.subplots(figsize=(max(6, 0.6 * len(names) + 2), 4))
    y = np.arange(len(names))
    ax.barh(y, change, xerr=err, color=colors, capsize=3)
    ax.set_yticks(
        y, [n + ("  (not identifiable)" if result.std[n] is None else "") for n in names], fontsize=8
    )
    ax.axvline(0.0, color="k", lw=0.5)
    ax.set_xlabel("change from the start, in resolutions (bar: 1 standard error)")
    ax.invert_yaxis()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
