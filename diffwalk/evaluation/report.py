"""The evaluation's files: ``evaluation.json``, ``evaluation.md`` (tables) and ``evaluation.png``."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from ..rundir import atomic_savefig, atomic_write_text, jsonable, write_json


def _f(x, fmt="{:.3f}") -> str:
    return "-" if x is None else fmt.format(x)


def _mw(d, fmt="{:.3f}") -> tuple[str, str]:
    if d is None:
        return "-", "-"
    return _f(d.get("mean"), fmt), _f(d.get("worst"), fmt)


def markdown(ev: dict) -> str:
    test, rob = ev.get("test"), ev.get("robustness") or {}
    lines = [f"# Evaluation: {ev.get('character')} ({ev.get('strength')} strength) imitating {ev.get('clip')}",
             "", f"Run `{ev.get('run')}`, method {ev.get('method')}.", ""]
    if ev.get("terrain"):
        t = {k: v for k, v in ev["terrain"].items() if v not in (None, 0, 0.0)}
        lines += [f"On the terrain `{t}` (`diffwalk evaluate --terrain`), not the run's own ground.", ""]
    if test:
        lines += [f"## Test: {test['worlds']} phase starts x {test['seconds']:g} s (deterministic, no noise)", "",
                  "| metric | mean | worst |", "|---|---|---|"]
        rows = [("pose error (root-relative) [m]", "pose_error_m"), ("pose error vs the raw clip [m]", "pose_error_raw_m"),
                ("pose error about the centre of mass [m]", "pose_error_com_m"),
                ("joint angle error [deg]", "joint_angle_error_deg"),
                ("root error, mean [m]", "root_error_mean_m"), ("root error, max [m]", "root_error_max_m"),
                ("root error, final [m]", "root_error_final_m"), ("along the path, mean [m]", "along_path_mean_m"),
                ("sideways, mean [m]", "sideways_mean_m"), ("heading error, mean [deg]", "heading_error_mean_deg"),
                ("mechanical power [W/kg]", "power_W_per_kg"), ("cost of transport", "cost_of_transport")]
        for label, key in rows:
            m, w = _mw(test.get(key), "{:.2f}" if key.endswith("_deg") else "{:.3f}")
            lines.append(f"| {label} | {m} | {w} |")
        swf = test["seconds_without_fall"]
        lines += [f"| starts without a fall | {test['worlds_without_fall']}/{test['worlds']} | "
                  f"{swf['worst']:.1f} s |", ""]
        lines += [f"For scale: the reference one physics step late scores {test['reference_one_step_lag_m']:.4f} m, "
                  f"its first pose held still {test['reference_frozen_start_m']:.3f} m.", ""]
        if "joints" in test:
            lines += ["| joint | limit [N m] | peak commanded [N m] | peak applied [N m] | peak applied [N m/kg] "
                      "| RMS [N m] | time at the limit |", "|---|---|---|---|---|---|---|"]
            for n, j in test["joints"].items():
                lines.append(f"| {n} | {j['limit_Nm']:.0f} | {j.get('peak_commanded_Nm', float('nan')):.1f} | "
                             f"{j['peak_Nm']:.1f} | {j['peak_Nm_per_kg']:.2f} | "
                             f"{j['rms_Nm']:.1f} | {100 * j['at_limit_fraction']:.1f} % |")
            lines.append("")
    if rob.get("pushes"):
        lines += ["## Pushes: 0.2 s on the pelvis, raised in 10 N steps until a fall within 5 s (DeepMimic's protocol)",
                  "", "| direction | largest force survived [N] | impulse [N s] | velocity change [m/s] | phases |",
                  "|---|---|---|---|---|"]
        for d, p in rob["pushes"].items():
            lines.append(f"| {d} | {p['largest_survived_N']:.0f} | {p['impulse_Ns']:.1f} | "
                         f"{p.get('velocity_change_m_s', 0):.2f} | {p['phases']} |")
        lines.append("")
    if rob.get("model_tests"):
        first = next(iter(rob["model_tests"].values()))
        lines += [f"## Noise and a changed world: {first['starts']} phase starts each", "",
                  "| test | falls | worst time without a fall [s] | pose error mean [m] | root error mean [m] |",
                  "|---|---|---|---|---|"]
        for name, t in rob["model_tests"].items():
            lines.append(f"| {name} | {t['falls']} | {t['seconds_without_fall']['worst']:.1f} | "
                         f"{t['pose_error_m']['mean']:.3f} | {t['root_error_mean_m']['mean']:.3f} |")
        lines.append("")
    if rob.get("mujoco"):
        m = rob["mujoco"]
        lines += [f"## MuJoCo: the policy drives the exported MJCF ({m['starts']} starts x {m['seconds']:g} s)", "",
                  f"Falls: {m['falls']} of {m['starts']}; worst time without a fall {m['seconds_without_fall']['worst']:.1f} s; "
                  f"pose error {m['pose_error_m']['mean']:.3f} m (worst {m['pose_error_m']['worst']:.3f}); "
                  f"root error {m['root_error_mean_m']['mean']:.3f} m.", ""]
    if rob.get("seconds"):
        lines += [f"Evaluation time: {rob['seconds']['total']:.0f} s.", ""]
    return "\n".join(lines)


def _pushes_panel(ax, rob: dict) -> None:
    names = list(rob["pushes"])
    vals = [rob["pushes"][n]["largest_survived_N"] for n in names]
    ax.bar(names, vals, color="tab:blue")
    for i, v in enumerate(vals):
        ax.text(i, v, f"{v:.0f} N", ha="center", va="bottom", fontsize=8)
    ax.set_ylabel("largest push survived (0.2 s) [N]")
    ax.set_title("pushes on the pelvis")


def _model_tests_panel(ax, rob: dict) -> None:
    names = list(rob["model_tests"])
    ok = [t["starts"] - t["falls"] for t in rob["model_tests"].values()]
    S = next(iter(rob["model_tests"].values()))["starts"]
    ax.barh(names, ok, color=["tab:green" if o == S else "tab:red" for o in ok])
    ax.set_xlim(0, S)
    ax.set_xlabel(f"starts without a fall (of {S})")
    ax.set_title("noise and a changed world")
    ax.invert_yaxis()
    ax.tick_params(axis="y", labelsize=7)


def _effort_panel(ax, test: dict) -> None:
    names = list(test["joints"])
    peak = [test["joints"][n]["peak_Nm"] for n in names]
    lim = [test["joints"][n]["limit_Nm"] for n in names]
    rms = [test["joints"][n]["rms_Nm"] for n in names]
    y = range(len(names))
    ax.barh(y, lim, color="0.85", label="torque limit")
    ax.barh(y, peak, color="tab:orange", height=0.6, label="peak")
    ax.barh(y, rms, color="tab:blue", height=0.3, label="RMS")
    ax.set_yticks(list(y), names, fontsize=7)
    ax.invert_yaxis()
    ax.set_xlabel("drive torque [N m] (test rollouts)")
    ax.legend(fontsize=7)
    ax.set_title("effort")


def plot(ev: dict, art, path: Path) -> None:
    """one panel per part the evaluation has: pushes, the noise and model tests, effort (an
    evaluation with ``--no-robustness`` has the effort panel alone)"""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rob = ev.get("robustness") or {}
    test = ev.get("test") or {}
    panels = ([(_pushes_panel, rob)] if rob.get("pushes") else []) \
        + ([(_model_tests_panel, rob)] if rob.get("model_tests") else []) \
        + ([(_effort_panel, test)] if test.get("joints") else [])
    fig, ax = plt.subplots(1, max(len(panels), 1), figsize=(5.4 * max(len(panels), 1) + 0.4, 4.8), squeeze=False)
    for a, (draw, data) in zip(ax[0], panels):
        draw(a, data)
    if not panels:
        ax[0, 0].axis("off")
        ax[0, 0].text(0.5, 0.5, "no test rollouts, pushes or model tests to show", ha="center", va="center")
    fig.suptitle(f"{ev.get('character')} ({ev.get('strength')}) imitating {Path(str(ev.get('clip'))).name}",
                 fontsize=10)
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=90)
    plt.close(fig)


def write_evaluation(out: Path, ev: dict, art) -> None:
    """evaluation.json, evaluation.md, evaluation.png in ``out`` (each written atomically)"""
    ev = dict(ev)
    if dataclasses.is_dataclass(ev.get("config")):
        ev["config"] = dataclasses.asdict(ev["config"])
    write_json(out / "evaluation.json", jsonable(ev))
    atomic_write_text(out / "evaluation.md", markdown(ev) + "\n")
    plot(ev, art, out / "evaluation.png")
