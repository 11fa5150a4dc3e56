"""Learning curve by number of training performers: ``python -m training.learning_curve --mocap DIR --mocap-extra DIR
--out out/curve``.

Would more people's motion reach the issue's goals, and about how many? For each leave-one-performer-out fold of
:func:`training.crossval.folds` the recipe is trained exactly as the benchmark trains it
(:func:`training.default_model.recipe_predictor`, one seed, :data:`~training.default_model.FOLD_EPOCHS` epochs,
at most :data:`~training.default_model.FOLD_MAX_FRAMES` real training frames plus the recipe's augmented copy,
capped by :func:`training.crossval.run_folds`), but on only ``k`` of the fold's training performer groups
(``armnet.mocap.labels_from_name`` groups), drawn by :func:`draw_order`: the same frame budget at every ``k``, so
only the number of people changes (a small ``k`` whose people hold fewer frames than the cap trains on all of
theirs: the table says how many). Every held-out frame is measured once (IK elbow error, cm); the folds pool per
``k`` (and per source), and :func:`fit_power` / :func:`fit_log` extrapolate the pooled mean in ``k``.

Writes ``<out>/curve.json`` (resumable: fold results already there with the same settings are kept),
``<out>/curve.md`` (the tables and fits) and, with ``--plot``, the figure; prints progress to stderr and
``name=value`` lines and the tables to stdout.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from training import crossval, data
from training import default_model as dm

KS = (2, 3, 4, 5, 7, 9, 0)  # numbers of training performer groups; 0: all of the fold's
GOAL_CM = crossval.GOALS_CM["lopo"]  # the LOPO mean goal


def draw_order(groups: dict[str, str], rng: np.random.Generator) -> list[str]:
    """The performer groups (``{group: source}``) in draw order: first one group of each source (the sources in
    random order, a random group of each), then the other groups in random order. The first ``k`` are the
    ``k``-subset: nested in ``k`` (a larger subset adds people to a smaller one), and every source is represented
    once ``k`` reaches the number of sources (below that, ``k`` different sources)."""
    by_source: dict[str, list[str]] = {}
    for g in sorted(groups):
        by_source.setdefault(groups[g], []).append(g)
    first = [str(rng.choice(by_source[s])) for s in rng.permutation(sorted(by_source))]
    rest = [str(g) for g in rng.permutation(sorted(set(groups) - set(first)))]
    return first + rest


def subset(groups: dict[str, str], k: int, rng: np.random.Generator) -> list[str]:
    """The sorted ``k``-subset of :func:`draw_order` (``k`` <= 0 or more than there are: every group)."""
    order = draw_order(groups, rng)
    return sorted(order if k <= 0 else order[:k])


def fold_groups(fold: crossval.Fold, arms) -> dict[str, str]:
    """``{performer group: source}`` of a fold's training arms."""
    return {a.labels["performer"]: a.labels["source"] for a in fold.split(arms)[0]}


def draw_rng(draw: int, fold_index: int) -> np.random.Generator:
    """The subset draw's generator of one fold: the same for every ``k`` (so the subsets are nested)."""
    return np.random.default_rng([draw, fold_index])


def run(mocap_dirs, out: Path, ks=KS, draws=(0,), seeds=(0,), epochs: int = dm.FOLD_EPOCHS,
        max_frames: int = dm.FOLD_MAX_FRAMES, log=sys.stderr) -> dict:
    """Train and measure every (draw, k, LOPO fold); returns the report (also ``<out>/curve.json``), each entry
    ``"<draw>|<k>|<fold>"`` with the groups, the training frames and the held-out IK distances per source (in
    ``<out>/dist/``). A subset equal to one already measured in the same fold (every group: the same for every
    draw) is not trained again."""
    from training.default_model import recipe_predictor

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    arms = data.with_up_all(crossval.load_arms(mocap_dirs, log=log), dm.UP)  # as crossval_figures
    fold_list = crossval.folds(arms, protocols=("lopo",))
    report: dict = {"folds": [f.name for f in fold_list], "epochs": epochs, "max_frames": max_frames,
                    "seeds": list(seeds), "entries": {}}
    path = out / "curve.json"
    if path.exists():
        old = json.loads(path.read_text())
        if all(old.get(k) == report[k] for k in ("folds", "epochs", "max_frames", "seeds")):
            report["entries"] = old.get("entries", {})
    report["group_sources"] = {a.labels["performer"]: a.labels["source"] for a in arms}
    report["held_out_sources"] = {f.name: sorted({a.labels["source"] for a in f.split(arms)[1]}) for f in fold_list}
    path.write_text(json.dumps(report, indent=1))
    train_fn = recipe_predictor(seeds=tuple(seeds), max_epochs=epochs)
    for draw in draws:
        for k in ks:
            for i, fold in enumerate(fold_list):
                key = f"{draw}|{k}|{fold.name}"
                groups = fold_groups(fold, arms)
                chosen = subset(groups, k, draw_rng(draw, i))
                if key in report["entries"]:
                    continue
                same = next((v for v in report["entries"].values()
                             if v["fold"] == fold.name and v["groups"] == chosen), None)
                if same is not None:
                    report["entries"][key] = dict(same, draw=draw, k=k, reused=True)
                    path.write_text(json.dumps(report, indent=1))
                    continue
                print(f"draw {draw}, k={k or 'all'} ({len(chosen)}), fold {fold.name}: {', '.join(chosen)}",
                      file=log, flush=True)
                t0 = time.time()
                fold_arms = [a for a in arms if a.labels["performer"] in chosen or a.labels["performer"] in fold.held_out]
                (fr,) = crossval.run_folds(fold_arms, [fold], train_fn, max_train_frames=max_frames,
                                           out_dir=out / "models" / f"draw{draw}_k{k}", log=log)
                dist_file = out / "dist" / f"draw{draw}_k{k}_{fold.name}.npz"
                dist_file.parent.mkdir(parents=True, exist_ok=True)
                res = fr.results["model"]
                by_source = {s: crossval.distances([r for r in res if r.arm.labels["source"] == s]).astype(np.float32)
                             for s in sorted({r.arm.labels["source"] for r in res})}
                np.savez_compressed(dist_file, **by_source)
                report["entries"][key] = {
                    "draw": draw, "k": k, "fold": fold.name, "groups": chosen, "n_groups": len(chosen),
                    "available_groups": len(groups),
                    "sources": sorted({groups[g] for g in chosen}), "train_frames": fr.train_frames,
                    "available_frames": data.n_frames([a for a in arms if a.labels["performer"] in chosen]),
                    "dist": str(dist_file.relative_to(out)), "seconds": round(time.time() - t0, 1)}
                path.write_text(json.dumps(report, indent=1))
    return report


def pooled(report: dict, out: Path) -> dict:
    """``{draw: {k: {"overall": summary, "per_source": {...}, "n_groups": mean over folds, "frames": total,
    "folds": n}}}`` of the (draw, k) measured on every fold, every held-out frame of the folds once (``k`` as a
    string)."""
    from armnet.metrics import error_summary

    acc: dict = {}
    for v in report["entries"].values():
        cell = acc.setdefault(v["draw"], {}).setdefault(str(v["k"]), {"dist": {}, "groups": [], "frames": [],
                                                                         "short": 0, "folds": []})
        with np.load(Path(out) / v["dist"]) as z:
            for s in z.files:
                cell["dist"].setdefault(s, []).append(z[s])
        cell["groups"].append(v["n_groups"])
        cell["frames"].append(v["train_frames"])
        cell["short"] += v["train_frames"] < report["max_frames"] * 0.99
        cell["folds"].append(v["fold"])
    res: dict = {}
    for draw, by_k in sorted(acc.items()):
        for k, c in by_k.items():
            if len(c["folds"]) < len(report.get("folds", c["folds"])):
                continue  # a (draw, k) not measured on every fold yet
            every = np.concatenate([d for ds in c["dist"].values() for d in ds])
            res.setdefault(str(draw), {})[k] = {
                "overall": error_summary(every),
                "per_source": {s: error_summary(np.concatenate(ds)) for s, ds in sorted(c["dist"].items())},
                "n_groups": float(np.mean(c["groups"])), "min_frames": int(min(c["frames"])),
                "mean_frames": float(np.mean(c["frames"])), "folds_short_of_cap": int(c["short"]),
                "folds": len(c["folds"])}
    return res


def fit_power(k, err, cs=np.linspace(0.2, 3.0, 281), goal: float = GOAL_CM) -> dict:
    """Least-squares ``err ~ a + b * k**(-c)`` (``c`` on a grid of 0.2-3, ``a``, ``b`` linear for each; a
    smaller exponent is a straight line in ln k with an asymptote far below, which the points cannot tell from
    ``log``); the ``k`` where
    it reaches ``goal`` (None when the asymptote ``a`` is above it)."""
    k, err = np.asarray(k, float), np.asarray(err, float)
    best = None
    for c in cs:
        x = np.stack([np.ones_like(k), k ** -c], 1)
        coef, *_ = np.linalg.lstsq(x, err, rcond=None)
        sse = float(((x @ coef - err) ** 2).sum())
        if best is None or sse < best[0]:
            best = (sse, float(coef[0]), float(coef[1]), float(c))
    assert best is not None
    sse, a, b, c = best
    k_goal = (b / (goal - a)) ** (1 / c) if goal > a and b > 0 else None
    return {"a": a, "b": b, "c": c, "rms_cm": (sse / len(k)) ** 0.5, "k_goal": k_goal}


def fit_log(k, err, goal: float = GOAL_CM) -> dict:
    """Least-squares ``err ~ alpha + beta * ln k``; the ``k`` where it reaches ``goal`` (None: not falling)."""
    k, err = np.asarray(k, float), np.asarray(err, float)
    x = np.stack([np.ones_like(k), np.log(k)], 1)
    (alpha, beta), *_ = np.linalg.lstsq(x, err, rcond=None)
    rms = float(np.sqrt(((x @ [alpha, beta] - err) ** 2).mean()))
    k_goal = float(np.exp((goal - alpha) / beta)) if beta < 0 else None
    return {"alpha": float(alpha), "beta": float(beta), "rms_cm": rms, "k_goal": k_goal}


def curve_points(pool: dict, draw: str | None = None) -> tuple[list[float], list[float], list[float]]:
    """(mean number of groups, pooled mean cm, pooled p95 cm) per ``k``, sorted by the number of groups; with
    ``draw`` None the points of every draw."""
    pts = [(v["n_groups"], v["overall"]["mean_cm"], v["overall"]["p95_cm"])
           for d, by_k in pool.items() if draw is None or d == draw for v in by_k.values()]
    pts.sort()
    return [p[0] for p in pts], [p[1] for p in pts], [p[2] for p in pts]


def fits(pool: dict, min_groups: float = 0.0) -> dict:
    """Fits of the pooled LOPO mean against the mean number of groups, on every draw's points together
    (``all``) and per draw, only points of at least ``min_groups``: ``power`` (free exponent), ``power_c1`` and
    ``power_c0.5`` (the exponent fixed: the asymptote for a given shape) and ``log``."""
    out = {}
    for name in ["all", *sorted(pool, key=int)]:
        n, mean, _ = curve_points(pool, None if name == "all" else name)
        n, mean = [x for x in n if x >= min_groups], [m for x, m in zip(n, mean) if x >= min_groups]
        if len(set(n)) >= 3:
            out[name] = {"power": fit_power(n, mean), "power_c1": fit_power(n, mean, [1.0]),
                         "power_c0.5": fit_power(n, mean, [0.5]), "log": fit_log(n, mean)}
    return out


def fits_by_source(pool: dict) -> dict:
    """``{source: {"power", "power_c1", "power_c0.5", "log"}}``: the fits of each held-out source's pooled mean
    (averaged over the draws) against the mean number of groups."""
    summary = over_draws(pool)
    sources = sorted({s for by in pool.values() for v in by.values() for s in v["per_source"]})
    out = {}
    for s in sources:
        pts = [(v["n_groups"], v[f"{s}_cm"]["mean"]) for v in summary.values() if f"{s}_cm" in v]
        if len({n for n, _ in pts}) >= 3:
            n, err = [p[0] for p in pts], [p[1] for p in pts]
            out[s] = {"power": fit_power(n, err), "power_c1": fit_power(n, err, [1.0]),
                      "power_c0.5": fit_power(n, err, [0.5]), "log": fit_log(n, err)}
    return out


def fits_p95(pool: dict, goal_cm: float = crossval.GOAL_P95_CM_LOPO) -> dict:
    """The fits of the pooled LOPO p95 (averaged over the draws) against the mean number of groups, the ``k``
    where each reaches ``goal_cm`` (the issue's p95 goal)."""
    summary = over_draws(pool)
    n, err = [v["n_groups"] for v in summary.values()], [v["p95_cm"]["mean"] for v in summary.values()]
    if len(set(n)) < 3:
        return {}
    return {"power": fit_power(n, err, goal=goal_cm), "power_c1": fit_power(n, err, [1.0], goal_cm),
            "power_c0.5": fit_power(n, err, [0.5], goal_cm), "log": fit_log(n, err, goal_cm)}


def over_draws(pool: dict) -> dict:
    """Per ``k``: the pooled figures' mean, standard deviation, min and max over the draws (``mean_cm``,
    ``p95_cm``, ``<source>_cm``), the mean number of groups, the fewest and the mean training frames of a fold and
    how many fold trainings (``short`` of ``fold_runs``) had fewer frames than the cap."""
    by_k: dict = {}
    for by in pool.values():
        for k, v in by.items():
            c = by_k.setdefault(k, {"n_groups": v["n_groups"], "min_frames": v["min_frames"], "vals": {}, "short": 0,
                                    "fold_runs": 0, "frames": []})
            c["min_frames"] = min(c["min_frames"], v["min_frames"])
            c["short"] += v["folds_short_of_cap"]
            c["fold_runs"] += v["folds"]
            c["frames"].append(v["mean_frames"])
            c["vals"].setdefault("mean_cm", []).append(v["overall"]["mean_cm"])
            c["vals"].setdefault("p95_cm", []).append(v["overall"]["p95_cm"])
            for s, x in v["per_source"].items():
                c["vals"].setdefault(f"{s}_cm", []).append(x["mean_cm"])
    out = {}
    for k, c in sorted(by_k.items(), key=lambda kv: kv[1]["n_groups"]):
        out[k] = {"n_groups": c["n_groups"], "min_frames": c["min_frames"], "draws": len(c["vals"]["mean_cm"]),
                  "mean_frames": float(np.mean(c["frames"])), "short": c["short"], "fold_runs": c["fold_runs"],
                  **{name: {"mean": float(np.mean(x)), "sd": float(np.std(x, ddof=1)) if len(x) > 1 else 0.0,
                            "min": float(np.min(x)), "max": float(np.max(x))} for name, x in c["vals"].items()}}
    return out


def by_same_source(report: dict, out: Path) -> dict:
    """Which people help: every measured (draw, k, fold) subset by how many of its groups share the held-out
    performers' source. ``{"table": {fold: {n_same: [mean cm of the subsets, count]}}, "fit": {source: {"same",
    "other"}}}``: per held-out source, least squares of a subset's fold mean (cm) on ``ln(1 + same-source
    groups)`` and ``ln(1 + other-source groups)`` with one intercept per fold."""
    src, held = report["group_sources"], report["held_out_sources"]
    table: dict = {}
    rows = []
    seen = set()
    for v in report["entries"].values():
        if (v["fold"], tuple(v["groups"])) in seen:
            continue  # the same subset measured once (every group: one training for every draw)
        seen.add((v["fold"], tuple(v["groups"])))
        with np.load(Path(out) / v["dist"]) as z:
            cm = 100 * float(np.concatenate([z[s] for s in z.files]).mean())
        same = sum(src[g] in held[v["fold"]] for g in v["groups"])
        table.setdefault(v["fold"], {}).setdefault(same, []).append(cm)
        rows.append((v["fold"], same, len(v["groups"]) - same, cm))
    fit = {}
    for source in sorted({s for ss in held.values() for s in ss}):
        folds = [f for f in held if held[f] == [source]]
        r = [x for x in rows if x[0] in folds]
        if len(r) <= len(folds) + 2:
            continue
        x = np.array([[np.log1p(n_same), np.log1p(n_other)] + [float(f == g) for g in folds]
                      for f, n_same, n_other, _ in r])
        coef, *_ = np.linalg.lstsq(x, np.array([c for *_, c in r]), rcond=None)
        fit[source] = {"same": float(coef[0]), "other": float(coef[1]), "subsets": len(r)}
    return {"table": {f: {n: [float(np.mean(c)), len(c)] for n, c in sorted(t.items())} for f, t in table.items()},
            "fit": fit}


def _k_label(k: str) -> str:
    return "all" if k == "0" else k


def _fit_text(f: dict) -> str:
    parts = []
    for what in ("power", "power_c1", "power_c0.5"):
        p = f[what]
        goal = f"{p['k_goal']:.0f}" if p["k_goal"] else "never"
        parts.append(f"`{p['a']:.2f} + {p['b']:.2f} k^-{p['c']:.2f}` (rms {p['rms_cm']:.3f}; 1.0 cm at k = {goal})")
    lg = f["log"]
    goal = f"{lg['k_goal']:.0f}" if lg["k_goal"] else "never"
    parts.append(f"log `{lg['alpha']:.2f} {lg['beta']:+.3f} ln k` (rms {lg['rms_cm']:.3f}; 1.0 cm at k = {goal})")
    return "; ".join(parts)


def markdown(report: dict, pool: dict, fit: dict, out: Path, fit_k3: dict | None = None) -> str:
    """The curve's tables: per ``k`` the pooled LOPO figures over the draws; per draw and ``k`` the pooled LOPO
    mean (p95) and per source, the groups and frames; the per-fold means; the fits."""
    sources = sorted({s for by_k in pool.values() for v in by_k.values() for s in v["per_source"]})
    summary = over_draws(pool)
    head = (["k (mean groups per fold)", "draws", "LOPO mean over draws (sd; min-max)", "LOPO p95 (sd)"]
            + [f"LOPO {s}" for s in sources] + ["training frames of a fold: fewest / mean", "folds below the cap"])
    lines = ["Pooled LOPO figures per k over the subset draws (cm, IK, every held-out frame once per draw):", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for k, v in summary.items():
        m, p = v["mean_cm"], v["p95_cm"]
        cells = [f"{_k_label(k)} ({v['n_groups']:.1f})", str(v["draws"]),
                 f"{m['mean']:.2f} ({m['sd']:.2f}; {m['min']:.2f}-{m['max']:.2f})", f"{p['mean']:.2f} ({p['sd']:.2f})"]
        cells += [f"{v[f'{s}_cm']['mean']:.2f}" if f"{s}_cm" in v else "-" for s in sources]
        cells += [f"{v['min_frames']} / {v['mean_frames']:.0f}", f"{v['short']} of {v['fold_runs']}"]
        lines.append("| " + " | ".join(cells) + " |")
    head = (["draw", "k (groups)", "LOPO mean (p95)"] + [f"LOPO {s}" for s in sources]
            + ["training frames per fold (min / mean)", "folds below the cap"])
    lines += ["", "Per draw:", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for draw, by_k in pool.items():
        for k, v in sorted(by_k.items(), key=lambda kv: kv[1]["n_groups"]):
            cells = [draw, f"{_k_label(k)} ({v['n_groups']:.1f})",
                     f"{v['overall']['mean_cm']:.2f} ({v['overall']['p95_cm']:.2f})"]
            cells += [f"{v['per_source'][s]['mean_cm']:.2f}" if s in v["per_source"] else "-" for s in sources]
            cells += [f"{v['min_frames']} / {v['mean_frames']:.0f}", f"{v['folds_short_of_cap']} of {v['folds']}"]
            lines.append("| " + " | ".join(cells) + " |")
    folds = report["folds"]
    lines += ["", "Per fold, mean cm (training groups; training frames):", "",
              "| draw | k | " + " | ".join(folds) + " |", "|" + "---|" * (len(folds) + 2)]
    cells_by: dict = {}
    for v in report["entries"].values():
        with np.load(Path(out) / v["dist"]) as z:
            d = np.concatenate([z[s] for s in z.files])
        cells_by.setdefault((v["draw"], v["k"]), {})[v["fold"]] = (f"{100 * d.mean():.2f} ({v['n_groups']}; "
                                                                   f"{v['train_frames']})")
    for (draw, k), row in sorted(cells_by.items(), key=lambda kv: (kv[0][0], kv[0][1] or 99)):
        lines.append(f"| {draw} | {_k_label(str(k))} | " + " | ".join(row.get(f, "-") for f in folds) + " |")
    lines += ["", "Per fold, mean cm over the draws (min-max):", "", "| k | " + " | ".join(folds) + " |",
              "|" + "---|" * (len(folds) + 1)]
    for k in sorted({k for _, k in cells_by}, key=lambda k: k or 99):
        vals = {f: [float(row[f].split()[0]) for (d, kk), row in cells_by.items() if kk == k and f in row]
                for f in folds}
        lines.append(f"| {_k_label(str(k))} | " + " | ".join(
            f"{np.mean(v):.2f} ({min(v):.2f}-{max(v):.2f})" if v else "-" for v in vals.values()) + " |")
    if "group_sources" in report:
        same = by_same_source(report, out)
        n_max = max(n for t in same["table"].values() for n in t)
        lines += ["", "Per fold, mean cm (number of distinct subsets) by how many training groups share the held-out "
                  "performers' source:", "", "| fold | " + " | ".join(f"{n} same-source" for n in range(n_max + 1))
                  + " |", "|" + "---|" * (n_max + 2)]
        for f, t in same["table"].items():
            lines.append(f"| {f} | " + " | ".join(f"{t[n][0]:.2f} ({t[n][1]})" if n in t else "-"
                                                  for n in range(n_max + 1)) + " |")
        lines += ["", "Least squares per held-out source, a subset's fold mean (cm) on ln(1 + same-source groups) and "
                  "ln(1 + other-source groups), one intercept per fold:", ""]
        lines += [f"- held-out {s}: {v['same']:+.2f} cm per ln(1 + same-source groups), {v['other']:+.2f} cm per "
                  f"ln(1 + other-source groups) ({v['subsets']} subsets)" for s, v in same["fit"].items()]
    for title, fset in (("every k", fit), ("k >= 3 only", fit_k3 or {})):
        if not fset:
            continue
        lines += ["", f"Fits of the pooled LOPO mean (cm) against the number of training groups k ({title}; a "
                  "fold's 'all' at its own count, the points at their mean over the folds): free exponent, exponent "
                  "1, exponent 0.5, log-linear:", ""]
        lines += [f"- draw {name}: {_fit_text(f)}" for name, f in fset.items()]
        if title == "every k":
            lines += [f"- held-out {src} performers (means over the draws): {_fit_text(f)}"
                      for src, f in fits_by_source(pool).items()]
            if fits_p95(pool):
                lines.append(f"- the pooled p95 (means over the draws; 3.0 cm instead of 1.0): "
                             f"{_fit_text(fits_p95(pool)).replace('1.0 cm at', '3.0 cm at')}")
        per_draw = [f["power"]["a"] for name, f in fset.items() if name != "all"]
        if len(per_draw) > 1:
            lines.append(f"- asymptote a of the free fits over the draws: mean {np.mean(per_draw):.2f}, sd "
                         f"{np.std(per_draw, ddof=1):.2f}, min {np.min(per_draw):.2f}, max {np.max(per_draw):.2f}")
    return "\n".join(lines) + "\n"


def print_figures(pool: dict, fit: dict, fit_k3: dict | None = None, report: dict | None = None,
                  out: Path = Path("."), file=sys.stdout) -> None:
    """``name=value`` lines: per ``k`` the figures over the draws (``curve_lopo_cm_k<k>_mean``, ``_sd``, p95, per
    source), each draw's pooled mean (``curve_lopo_cm_d<draw>_k<k>``), the fits (``curve_fit_<fit>_<draw>_<x>``)."""
    for k, v in over_draws(pool).items():
        key = f"k{_k_label(k)}"
        print(f"curve_groups_{key}={v['n_groups']:.1f}", file=file)
        print(f"curve_draws_{key}={v['draws']}", file=file)
        print(f"curve_min_train_frames_{key}={v['min_frames']}", file=file)
        for name, x in v.items():
            if isinstance(x, dict):
                print(f"curve_lopo_{name}_{key}_mean={x['mean']:.3f}", file=file)
                if name in ("mean_cm", "p95_cm"):
                    print(f"curve_lopo_{name}_{key}_sd={x['sd']:.3f}", file=file)
    for draw, by_k in pool.items():
        for k, v in sorted(by_k.items(), key=lambda kv: kv[1]["n_groups"]):
            print(f"curve_lopo_cm_d{draw}_k{_k_label(k)}={v['overall']['mean_cm']:.3f}", file=file)
    if report is not None and "group_sources" in report:
        for s, v in by_same_source(report, out).get("fit", {}).items():
            print(f"curve_same_source_cm_per_ln_{s}={v['same']:.3f}", file=file)
            print(f"curve_other_source_cm_per_ln_{s}={v['other']:.3f}", file=file)
    for src, f in [*fits_by_source(pool).items(), ("p95", fits_p95(pool))]:
        for what, d in f.items():
            for k in ("a", "c", "k_goal") if what.startswith("power") else ("alpha", "beta", "k_goal"):
                print(f"curve_fit_{src}_{what}_{k}={'none' if d[k] is None else f'{d[k]:.3f}'}", file=file)
    for suffix, fset in (("", fit), ("_k3", fit_k3 or {})):
        for name, f in fset.items():
            for what, d in f.items():
                keys = list(d) if name == "all" else ["a", "k_goal"] if what == "power" else []
                for k in keys:
                    x = d[k]
                    print(f"curve_fit{suffix}_{what}_{name}_{k}={'none' if x is None else f'{x:.3f}'}", file=file)


def plot(pool: dict, fit: dict, path: Path, title: str = "", others: dict | None = None) -> Path:
    """Pooled LOPO mean (left) and p95 (right) against the number of training groups (log axis): every draw
    (faint), their mean, per held-out source (mean over the draws), the power fit of all draws and the goals;
    ``others`` (``{label: pool}``, e.g. another frame budget) as their draws' means."""
    from training.experiment_plots import pyplot, save_figure

    plt = pyplot()
    summary = over_draws(pool)
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for i, draw in enumerate(pool):
        n, mean, p95 = curve_points(pool, draw)
        ax[0].plot(n, mean, "-", color="C0", alpha=0.2, lw=0.8, label="one subset draw" if i == 0 else None)
        ax[1].plot(n, p95, "-", color="C3", alpha=0.2, lw=0.8, label="one subset draw" if i == 0 else None)
    n = [v["n_groups"] for v in summary.values()]
    ax[0].errorbar(n, [v["mean_cm"]["mean"] for v in summary.values()], [v["mean_cm"]["sd"] for v in summary.values()],
                   fmt="-o", color="C0", capsize=3, label="pooled LOPO mean, mean (sd) over draws")
    ax[1].errorbar(n, [v["p95_cm"]["mean"] for v in summary.values()], [v["p95_cm"]["sd"] for v in summary.values()],
                   fmt="-o", color="C3", capsize=3, label="pooled LOPO p95, mean (sd) over draws")
    sources = sorted({s for by in pool.values() for v in by.values() for s in v["per_source"]})
    for j, s in enumerate(sources):
        ax[0].plot(n, [v[f"{s}_cm"]["mean"] for v in summary.values()], ":s", color=f"C{j + 1}", ms=4,
                   label=f"held-out {s} performers")
    for j, (label, other) in enumerate((others or {}).items()):
        o = over_draws(other)
        for a, key in ((ax[0], "mean_cm"), (ax[1], "p95_cm")):
            a.plot([v["n_groups"] for v in o.values()], [v[key]["mean"] for v in o.values()], "-^",
                   color=f"C{j + 4}", ms=4, label=label)
    if "all" in fit:
        p = fit["all"]["power"]
        kk = np.geomspace(1.8, 100, 200)
        ax[0].plot(kk, p["a"] + p["b"] * kk ** -p["c"], "--", color="k", lw=1,
                   label=f"fit {p['a']:.2f} + {p['b']:.2f} k^-{p['c']:.2f}")
        lg = fit["all"]["log"]
        ax[0].plot(kk, lg["alpha"] + lg["beta"] * np.log(kk), "-.", color="0.5", lw=1,
                   label=f"log fit {lg['alpha']:.2f} {lg['beta']:+.2f} ln k")
    ax[0].axhline(GOAL_CM, color="g", lw=1, label="goal: mean 1.0 cm")
    ax[1].axhline(3.0, color="g", lw=1, label="goal: p95 3 cm")
    for a, t in zip(ax, ("elbow error with IK, mean (cm)", "elbow error with IK, p95 (cm)")):
        a.set_xscale("log")
        a.set_xlim(1.8, 110)
        a.set_xticks([2, 3, 4, 5, 7, 10, 20, 30, 50, 100])
        a.set_xticklabels(["2", "3", "4", "5", "7", "10", "20", "30", "50", "100"])
        a.minorticks_off()
        a.set_xlabel("training performer groups k (same frame budget)")
        a.set_ylabel(t)
        a.set_ylim(bottom=0)
        a.grid(alpha=0.3, which="both")
        a.legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    return save_figure(fig, path)


def main(argv=None) -> int:
    import os

    import torch

    torch.set_num_threads(1)
    p = argparse.ArgumentParser(prog="python -m training.learning_curve", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--mocap", default=os.environ.get("ARMNET_MOCAP_DIR"))
    p.add_argument("--mocap-extra", default=os.environ.get("ARMNET_MOCAP_EXTRA_DIR"))
    p.add_argument("--out", default="out/curve")
    p.add_argument("--k", nargs="+", type=int, default=list(KS), help="numbers of training groups (0: all)")
    p.add_argument("--draws", nargs="+", type=int, default=[0], help="subset draws (rng seeds; default 0)")
    p.add_argument("--seeds", nargs="+", type=int, default=[0], help="the members' seeds (default: 0)")
    p.add_argument("--epochs", type=int, default=dm.FOLD_EPOCHS)
    p.add_argument("--max-frames", type=int, default=dm.FOLD_MAX_FRAMES,
                   help="real training frames per fold (plus the recipe's augmented copy)")
    p.add_argument("--plot", help="write the figure here (e.g. docs/learning_curve.png)")
    p.add_argument("--title", default="", help="the figure's title")
    p.add_argument("--compare", nargs="*", default=[], metavar="OUT=LABEL",
                   help="other runs' --out folders (curve.json) drawn in the figure as their draws' means")
    p.add_argument("--table-only", action="store_true", help="no training: the tables of what curve.json holds")
    a = p.parse_args(argv)
    out = Path(a.out)
    if a.table_only:
        report = json.loads((out / "curve.json").read_text())
    else:
        if not a.mocap:
            raise SystemExit("learning_curve: give --mocap DIR (or set ARMNET_MOCAP_DIR)")
        report = run([a.mocap, a.mocap_extra], out, a.k, a.draws, a.seeds, a.epochs, a.max_frames)
    pool = pooled(report, out)
    fit, fit_k3 = fits(pool), fits(pool, min_groups=3)
    print_figures(pool, fit, fit_k3, report, out)
    table = markdown(report, pool, fit, out, fit_k3)
    (out / "curve.md").write_text(table)
    (out / "curve_pooled.json").write_text(json.dumps({"pooled": pool, "over_draws": over_draws(pool), "fits": fit,
                                                       "fits_k3": fit_k3}, indent=1))
    print(table)
    if a.plot:
        others = {}
        for spec in a.compare:
            d, _, label = spec.partition("=")
            others[label or d] = pooled(json.loads((Path(d) / "curve.json").read_text()), Path(d))
        title = a.title or (f"v5 recipe, {report['max_frames']:,} real training frames per fold (+ augmented copy), "
                            f"{report['epochs']} epochs: LOPO folds pooled, by number of training performer groups")
        print(f"plot: {plot(pool, fit, Path(a.plot), title, others)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
