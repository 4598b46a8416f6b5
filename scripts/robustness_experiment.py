"""Compare trained gaits over the robustness suite: a table and a survival-by-condition plot.

    python scripts/robustness_experiment.py \\
        --result "open loop=walker-open.json" "open loop, randomized=walker-random.json" \\
        --result "phase reset, randomized=walker-reset.json" ... \\
        --runs "open loop=runs/walker-seeds" ... \\
        --out robustness_experiment.json --plot robustness.png

Each ``--result LABEL=FILE`` is a JSON written by ``scripts/robustness.py`` (one robot's
gaits over the suite); the results of both robots may be mixed, and each robot gets a
panel of the plot. ``LABEL=FILE,FILE...`` pools the gaits of several such JSONs (seeds
run in batches) into one variant: its survival per condition is over all their gaits.
``--runs LABEL=DIR[,DIR...]`` (optional) points at the
``train_seeds.py`` folders that trained that label's gaits (their ``seed*/result.json``,
whose env picks the robot), for the rollouts at which each seed met the nominal
criterion, which gait each run handed back (its champion, or without one its final mean)
and whether that gait meets the nominal criterion. Prints a markdown table (survival by
group, overall, walking overall, nominal criterion) and writes JSON with, per robot and
label, ``overall_survival``, ``survival_by_group``, ``survival_by_condition``,
``criterion_rollouts``, ``reported`` and ``reported_meets_criterion``, and, from results
that have them, ``overall_walking``, ``walking_by_group``, ``walking_by_condition`` and
``per_gait_walking`` (survival counts every episode that does not fall; walking only
those whose robot still advances: ``scripts/robustness.py``). In the plot, a bar's solid
part is walking and its hatched part the episodes that survive without walking.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import sys

import numpy as np


def labelled(items: list[str]) -> list[tuple[str, str]]:
    out = []
    for item in items:
        label, sep, path = item.partition("=")
        if not sep:
            raise SystemExit(f"robustness_experiment.py: expected LABEL=PATH, got {item!r}")
        out.append((label, path))
    return out


def seed_results(run_dirs: str) -> list[dict]:
    """The ``seed*/result.json`` of each comma-separated folder in turn, by seed."""
    out = []
    for run_dir in run_dirs.split(","):
        seeds = sorted(glob.glob(os.path.join(run_dir, "seed*", "result.json")),
                       key=lambda p: int(os.path.basename(os.path.dirname(p))[4:]))
        for path in seeds:
            with open(path) as f:
                out.append(json.load(f))
    return out


def robot(env: str) -> str:
    return "walker" if env.startswith("walker") else "quadruped"


MEASURES = ("survival", "walking")  # what a scripts/robustness.py JSON counts per episode


def measures_of(r: dict) -> tuple[str, ...]:
    """The :data:`MEASURES` that a suite result holds (walking: results that count it)."""
    return tuple(k for k in MEASURES if f"overall_{k}" in r)


def pooled(paths: list[str]) -> dict:
    """The ``scripts/robustness.py`` JSON of ``paths`` as one: for several, their gaits
    pooled (each condition's survival over all of them, each group's the mean of its
    conditions', overall the mean over every gait and condition). SystemExit for files
    of other robots, feedbacks or conditions."""
    loaded = []
    for path in paths:
        with open(path) as f:
            loaded.append(json.load(f))
    if len(loaded) == 1:
        return loaded[0]
    first = loaded[0]
    for path, r in zip(paths[1:], loaded[1:], strict=True):
        if ((r["env"], r["feedback"], [(c["group"], c["condition"]) for c in r["conditions"]])
                != (first["env"], first["feedback"],
                    [(c["group"], c["condition"]) for c in first["conditions"]])):
            raise SystemExit(f"robustness_experiment.py: {path} is not of {paths[0]}'s robot, "
                             f"feedback and conditions: it cannot be pooled with it")
    gaits = [len(r["per_gait_survival"]) for r in loaded]
    if len({r.get("walking_speed_mps") for r in loaded}) > 1:
        raise SystemExit(f"robustness_experiment.py: {', '.join(paths)} count walking at "
                         "different speeds (or some not at all): they cannot be pooled")
    measures = measures_of(first)
    rows = [dict(group=c["group"], condition=c["condition"],
                 **{k: float(np.average([r["conditions"][i][k] for r in loaded],
                                        weights=gaits)) for k in measures})
            for i, c in enumerate(first["conditions"])]
    groups = list(dict.fromkeys(row["group"] for row in rows))
    out = dict(env=first["env"], feedback=first["feedback"], conditions=rows)
    for k in measures:
        per_gait = [v for r in loaded for v in r[f"per_gait_{k}"]]
        out.update({f"per_gait_{k}": per_gait, f"overall_{k}": float(np.mean(per_gait)),
                    f"{k}_by_group": {g: float(np.mean([row[k] for row in rows
                                                        if row["group"] == g]))
                                      for g in groups}})
    if "walking" in measures:
        out["walking_speed_mps"] = first["walking_speed_mps"]
    return out


def collect(results: list[tuple[str, str]], runs: list[tuple[str, str]]) -> dict:
    """{robot: {label: summary}} from the suite results; each summary's
    ``criterion_rollouts`` (per seed, None: never met) from the runs of its label and
    robot."""
    trained: dict = {}
    for label, dirs in runs:
        for r in seed_results(dirs):
            trained.setdefault((robot(r["env"]), label), []).append(r)
    out: dict = {}
    for label, path in results:
        r = pooled(path.split(","))
        rows = r["conditions"]
        entry = dict(file=path, feedback=r["feedback"], n_gaits=len(r["per_gait_survival"]),
                     conditions=[f"{row['group']}: {row['condition']}" for row in rows])
        for k in measures_of(r):
            entry.update({f"overall_{k}": r[f"overall_{k}"], f"per_gait_{k}": r[f"per_gait_{k}"],
                          f"{k}_by_group": r[f"{k}_by_group"],
                          f"{k}_by_condition": [row[k] for row in rows]})
        if "walking_speed_mps" in r:
            entry["walking_speed_mps"] = r["walking_speed_mps"]
        if (robot(r["env"]), label) in trained:
            runs_ = trained[robot(r["env"]), label]
            entry["criterion_rollouts"] = [t["criterion_rollouts"] for t in runs_]
            entry["reported"] = [t["reported_params"] for t in runs_]
            entry["reported_meets_criterion"] = [t["reported_meets_criterion"] for t in runs_]
        out.setdefault(robot(r["env"]), {})[label] = entry
    return out


def table(out: dict) -> str:
    lines = []
    for name, by_label in out.items():
        groups = list(next(iter(by_label.values()))["survival_by_group"])
        lines += [f"{name}:", "",
                  "| gaits | " + " | ".join(groups) + " | overall | per seed | walking | "
                  "nominal criterion first met (rollouts) | handed-back gaits that meet it |",
                  "|---" * (len(groups) + 6) + "|"]
        for label, e in by_label.items():
            seeds = ", ".join(f"{v:.2f}" for v in e["per_gait_survival"])
            crit = e.get("criterion_rollouts")
            crit = "-" if crit is None else ", ".join("never" if c is None else str(c)
                                                      for c in crit)
            meets = e.get("reported_meets_criterion")
            meets = "-" if meets is None else f"{sum(map(bool, meets))} of {len(meets)}"
            walking = e.get("overall_walking")
            walking = "-" if walking is None else f"{walking:.3f}"
            lines.append(f"| {label} | " + " | ".join(f"{e['survival_by_group'][g]:.2f}"
                                                     for g in groups)
                         + f" | {e['overall_survival']:.3f} | {seeds} | {walking} | {crit} | "
                         f"{meets} |")
        lines.append("")
    return "\n".join(lines)


def plot(out: dict, path: str, only: list[str] | None = None):
    """The survival-by-condition bars of every robot's variants (those labelled in
    ``only``, if given), one panel per robot. For results that count walking, each bar's
    solid part is the walking episodes and its hatched part those that survive without
    walking. Returns the matplotlib figure, written to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if only is not None:
        out = {name: {k: v for k, v in by_label.items() if k in only}
               for name, by_label in out.items()}
        out = {name: by_label for name, by_label in out.items() if by_label}
        if not out:
            raise SystemExit("robustness_experiment.py: --plot-only names no --result label")
    rows = [int(np.ceil(len(by_label) / 2)) for by_label in out.values()]  # legend rows
    fig, axes = plt.subplots(len(out), 1, figsize=(12, sum(3.4 + 0.2 * r for r in rows)),
                             squeeze=False, height_ratios=[3.4 + 0.2 * r for r in rows])
    for ax, (name, by_label) in zip(axes[:, 0], out.items(), strict=True):
        labels = list(by_label)
        conditions = by_label[labels[0]]["conditions"]
        x = np.arange(len(conditions))
        width = 0.8 / len(labels)
        for k, label in enumerate(labels):
            e = by_label[label]
            if e["conditions"] != conditions:
                raise SystemExit(f"robustness_experiment.py: {e['file']} ran other conditions")
            at = x + (k - (len(labels) - 1) / 2) * width
            if "walking_by_condition" not in e:
                ax.bar(at, e["survival_by_condition"], width,
                       label=f"{label} (overall {e['overall_survival']:.3f})")
                continue
            # the walking part solid, the episodes that survive without walking hatched
            bars = ax.bar(at, e["walking_by_condition"], width,
                          label=f"{label} (survival {e['overall_survival']:.3f}, "
                                f"walking {e['overall_walking']:.3f})")
            ax.bar(at, np.subtract(e["survival_by_condition"], e["walking_by_condition"]),
                   width, bottom=e["walking_by_condition"], color=bars.patches[0].get_facecolor(),
                   alpha=0.35, hatch="///", lw=0)
        ax.set_xticks(x, [c.split(": ", 1)[1] for c in conditions], rotation=70, fontsize=7,
                      ha="right")
        ax.set_ylim(0, 1.05)
        ax.set_ylabel(f"{name}: survival")
        ax.axhline(0.9, color="0.4", lw=0.8, ls=":")
        ax.legend(fontsize=8, loc="lower left", bbox_to_anchor=(0.0, 1.0), ncol=2,
                  frameon=False)
        groups = [c.split(": ", 1)[0] for c in conditions]
        for i in range(1, len(groups)):  # a line between the suite's groups
            if groups[i] != groups[i - 1]:
                ax.axvline(i - 0.5, color="0.7", lw=0.6)
    walking = any("walking_by_condition" in e for by in out.values() for e in by.values())
    fig.suptitle("survival of 10 s episodes by condition, over each variant's seeds"
                 + ("; solid: walking, hatched: survived without walking" if walking else ""),
                 x=0.02, ha="left", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return fig


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--result", nargs="+", action="extend", required=True,
                    help="LABEL=FILE: a JSON of scripts/robustness.py")
    ap.add_argument("--runs", nargs="+", action="extend", default=[],
                    help="LABEL=DIR[,DIR...]: the train_seeds.py folders of that label's gaits")
    ap.add_argument("--out", default="robustness_experiment.json")
    ap.add_argument("--plot", default=None, help="write the survival-by-condition plot here")
    ap.add_argument("--plot-only", nargs="+", default=None, metavar="LABEL",
                    help="plot only these variants (default: all)")
    args = ap.parse_args(argv)
    out = collect(labelled(args.result), labelled(args.runs))
    print(table(out))
    with open(args.out, "w") as f:
        json.dump(out, f, indent=1)
    if args.plot:
        plot(out, args.plot, args.plot_only)
        print(f"wrote {args.plot}")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
