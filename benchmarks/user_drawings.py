"""User drawings: a suite of sketches a user would plausibly draw in the studio, none of which any preset is tuned on.

Each drawing is a real `SketchSpec` (strokes with weights, couplings where the env needs them), made into a target
the way the studio's "use as target" does (its samples labelled by stroke). The suite is the measure of the
product, not a set to tune to: keep it broad, and add drawings rather than reshape the ones that fail.

For each drawing and seed, one run of the default `fast` preset (rkl) as `smm-studio train --target DRAWING.npz`
builds it, then `smm-studio eval`'s evaluation of the last policy (50 stochastic episodes): when the goal first held
in the run's own evaluations (`matched`), the final precision / recall, mass TV beside its floor, and for drawings
of several strokes the largest gap between a stroke's share of the policy's states and its weight. Runs one after
another in this process; the time is the trainer's clock.

    python benchmarks/user_drawings.py --list                      # the drawings
    python benchmarks/user_drawings.py --export-targets DIR        # one target .npz per drawing
    python benchmarks/user_drawings.py --envs point-mass --minutes 2 --seeds 0 1 --json
    python benchmarks/user_drawings.py --envs pusher-draw --env-steps 250000 --set grad_pen_per_radius=false
    python benchmarks/user_drawings.py --smoke --json              # seconds per env: checks that it runs

In Python (the folder is not a package): `sys.path.insert(0, "benchmarks"); from user_drawings import DRAWINGS,
drawing_target`.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from bench_settings import checked_settings
from smm_studio.envs import get_spec
from smm_studio.sketch import Blob, Curve, Episode, Leg, Region, Ring, SketchSpec, sample_sketch
from smm_studio.targets import Target

CURVE_NOISE = {"point-mass": 0.3, "pusher-draw": 0.01}  # tube radius: the paper's 0.3 on point-mass, 1 cm on the arm
PUSHER_SHOULDER = (0.0, -0.6, 0.0)
PUSHER_TIP_START = (0.821, -0.5999, -0.000126)  # where every Pusher episode starts (targets/pusher_push.py's A)
PUSHER_OBJECT_Z = -0.275
FETCH_START = (1.34197, 0.74910)  # the gripper's start over the table centre (envs/fetch.py)


@dataclass(frozen=True)
class Drawing:
    name: str
    env: str
    kind: str  # open curve, closed curve, glyph, region, ring, blobs, episode
    description: str
    sketch: Callable[[], SketchSpec]


def drawing_target(drawing: Drawing, seed: int = 0) -> Target:
    """The drawing as the studio makes a target of it: its samples and stroke labels, the env's default horizon,
    the sketch JSON."""
    spec = get_spec(drawing.env)
    sketch = drawing.sketch()
    drawn = sample_sketch(sketch, spec.feature_names, np.random.default_rng(seed))
    return Target(drawn.samples, spec.feature_names, drawing.env, spec.default_horizon, name=drawing.name,
                  sketch=sketch.to_json(), stroke_names=drawn.stroke_names, stroke_labels=drawn.stroke_labels)


# --- point-mass: the paper's scale (the infinity is 12 across its lobes); the mass starts at the origin ----------

def _pm(*strokes, samples: int = 4000) -> SketchSpec:
    return SketchSpec("point-mass", samples=samples, strokes=list(strokes))


def _pm_curve(points, closed=False, weight=1.0, id=""):
    return Curve([(x, y, 0.0) for x, y in points], closed=closed, radius=CURVE_NOISE["point-mass"], weight=weight,
                 id=id)


def pm_wave() -> SketchSpec:
    return _pm(_pm_curve([(-12, 0), (-8, 5), (-4, -5), (0, 5), (4, -5), (8, 5), (12, 0)]))


def pm_heart() -> SketchSpec:
    return _pm(_pm_curve([(0, -9), (7, -2), (8, 4), (4, 7), (0, 4), (-4, 7), (-8, 4), (-7, -2)], closed=True))


def pm_letter_s() -> SketchSpec:
    return _pm(_pm_curve([(6, 6), (0, 8), (-6, 5), (-4, 1), (4, -1), (6, -5), (0, -8), (-6, -6)]))


def pm_letter_t() -> SketchSpec:
    """Two strokes of equal weight, as drawn: the bar, then the stem."""
    return _pm(_pm_curve([(-8, 8), (8, 8)], id="bar"), _pm_curve([(0, 8), (0, -8)], id="stem"))


def pm_triangle() -> SketchSpec:
    return _pm(Region("polygon", (0, 0, 0), (0, 0, 1), vertices=[(-10, -7), (10, -7), (0, 10)]))


def pm_ring() -> SketchSpec:
    """A filled annulus off-centre: a disc with a smaller disc carved out."""
    return _pm(Region("cylinder", (3, 2, 0), (9, 0, 1), id="disc"),
               Region("cylinder", (3, 2, 0), (6, 0, 1), subtract=True, id="hole"))


def pm_blobs_75_25() -> SketchSpec:
    return _pm(Blob((-7, 5, 0), 1.0, weight=3.0, id="major"), Blob((8, -4, 0), 1.0, weight=1.0, id="minor"))


def pm_three_blobs() -> SketchSpec:
    return _pm(Blob((0, 10, 0), 1.2, weight=0.5, id="top"), Blob((-9, -6, 0), 1.2, weight=0.3, id="left"),
               Blob((9, -6, 0), 1.2, weight=0.2, id="right"))


# --- Pusher Draw: the tip within 0.821 of the shoulder at (0, -0.6, 0), in front of the arm; 1 cm tubes ---------

def _pd(*strokes, samples: int = 8000) -> SketchSpec:
    return SketchSpec("pusher-draw", samples=samples, strokes=list(strokes))


def _pd_curve(points, closed=False, id=""):
    return Curve([tuple(float(c) for c in p) for p in points], closed=closed, radius=CURVE_NOISE["pusher-draw"],
                 group="tip", id=id)


def _circle(center, u, v, radius, count=8):
    """`count` control points of a circle in the plane spanned by unit vectors u and v."""
    a = np.linspace(0.0, 2 * np.pi, count, endpoint=False)
    return [np.asarray(center) + radius * (math.cos(t) * np.asarray(u) + math.sin(t) * np.asarray(v)) for t in a]


def pd_circle_flat() -> SketchSpec:
    """A horizontal circle of radius 15 cm in front of the shoulder."""
    return _pd(_pd_curve(_circle((0.5, -0.6, 0.1), (1, 0, 0), (0, 1, 0), 0.15), closed=True))


def pd_circle_upright() -> SketchSpec:
    """A vertical circle facing the arm (the y-z plane at x = 0.55)."""
    return _pd(_pd_curve(_circle((0.55, -0.6, 0.05), (0, 1, 0), (0, 0, 1), 0.15), closed=True))


def pd_ellipse_tilted() -> SketchSpec:
    """An ellipse in a plane tilted 45 degrees from the horizontal."""
    s = math.sqrt(0.5)
    a = np.linspace(0.0, 2 * np.pi, 10, endpoint=False)
    points = [(0.5 + 0.12 * s * math.cos(t), -0.6 + 0.2 * math.sin(t), 0.12 * s * math.cos(t)) for t in a]
    return _pd(_pd_curve(points, closed=True))


def pd_square_upright() -> SketchSpec:
    """A square outline, 30 cm a side, in the vertical x-z plane beside the shoulder (corners and edge midpoints)."""
    corners = [(0.35, -0.15), (0.5, -0.15), (0.65, -0.15), (0.65, 0.0), (0.65, 0.15), (0.5, 0.15), (0.35, 0.15),
               (0.35, 0.0)]
    return _pd(_pd_curve([(x, -0.35, z) for x, z in corners], closed=True))


def pd_line() -> SketchSpec:
    """A straight segment, 58 cm, rising across the front of the arm."""
    return _pd(_pd_curve([(0.45, -0.85, -0.1), (0.45, -0.35, 0.2)]))


def pd_wave() -> SketchSpec:
    """An open wave in the vertical plane x = 0.5."""
    y = np.linspace(-0.9, -0.3, 7)
    return _pd(_pd_curve([(0.5, yi, 0.12 * (-1) ** i) for i, yi in enumerate(y)]))


def pd_helix() -> SketchSpec:
    """Two turns of a helix of radius 12 cm rising 40 cm round a vertical axis."""
    t = np.linspace(0.0, 4 * np.pi, 17)
    return _pd(_pd_curve([(0.5 + 0.12 * math.cos(a), -0.6 + 0.12 * math.sin(a), -0.2 + 0.4 * a / t[-1]) for a in t]))


def pd_spiral_flat() -> SketchSpec:
    """Two turns of a flat spiral, 3 to 18 cm from its centre, in a horizontal plane."""
    t = np.linspace(0.0, 4 * np.pi, 17)
    r = 0.03 + 0.15 * t / t[-1]
    return _pd(_pd_curve([(0.5 + ri * math.cos(a), -0.6 + ri * math.sin(a), -0.1) for a, ri in zip(t, r)]))


def pd_letter_z() -> SketchSpec:
    """The letter Z, 40 cm tall, written in the vertical plane x = 0.5."""
    return _pd(_pd_curve([(0.5, -0.8, 0.2), (0.5, -0.4, 0.2), (0.5, -0.8, -0.2), (0.5, -0.4, -0.2)]))


def pd_box() -> SketchSpec:
    return _pd(Region("box", (0.45, -0.6, 0.0), (0.08, 0.15, 0.1), group="tip"))


def pd_ball() -> SketchSpec:
    return _pd(Region("sphere", (0.5, -0.3, 0.1), (0.1, 0.0, 0.0), group="tip"))


# --- Pusher Push: the object starts as the env draws it; the drawing pushes it to a goal of its own ------------

def _pp_push_to(goal_xy) -> SketchSpec:
    """Per imagined episode: the tip goes from its start to the object, pushes it to `goal_xy`, and both dwell
    there (the paper's episode shape, with a push leg, to another goal). The object's start region is the env's:
    a box round the model's goal (0.45, -0.05) less a 17 cm disc."""
    return SketchSpec("pusher-push", samples=20_000, heights={"object": PUSHER_OBJECT_Z}, strokes=[
        Blob(PUSHER_TIP_START, 0.0, group="tip", id="A"),
        Region("box", (0.45, -0.2, PUSHER_OBJECT_Z), (0.2, 0.15, 0.05), group="object", id="object-start"),
        Region("sphere", (0.45, -0.05, PUSHER_OBJECT_Z), (0.17, 0.0, 0.0), subtract=True, group="object",
               id="near-model-goal"),
        Blob((goal_xy[0], goal_xy[1], PUSHER_OBJECT_Z), 0.02, group="object", id="goal"),
    ], couplings=[Episode(start={"tip": "A", "object": "object-start"}, legs=[
        Leg(50, "move", {"tip": "@object"}),
        Leg(40, "move", {"object": "goal", "tip": "@object"}),
        Leg(50, "dwell", {"object": "goal", "tip": "@object"}),
    ])])


def pp_push_left() -> SketchSpec:
    return _pp_push_to((0.2, -0.25))


def pp_push_toward_arm() -> SketchSpec:
    return _pp_push_to((0.5, -0.5))


# --- Fetch Push: the block starts 8 cm from the gripper at the table centre; the gripper rides 4-6 cm from it ----

def _fetch(object_strokes, episode=None) -> SketchSpec:
    couplings = ([episode] if episode else []) + [Ring("gripper", "object", 0.04, 0.06)]
    return SketchSpec("fetch-push", samples=10_000, heights={"object": 0.425, "gripper": 0.435},
                      strokes=object_strokes, couplings=couplings)


def _fetch_start_ring() -> list[Region]:
    x, y = FETCH_START
    return [Region("cylinder", (x, y, 0.425), (0.09, 0.0, 0.05), group="object", id="start"),
            Region("cylinder", (x, y, 0.425), (0.07, 0.0, 0.05), subtract=True, group="object", id="start-hole")]


def _fetch_push_to(goal_xy) -> SketchSpec:
    """Per imagined episode: the block goes from its start to `goal_xy` in 60 steps, then stays there."""
    goal = Blob((goal_xy[0], goal_xy[1], 0.425), 0.01, group="object", id="goal")
    return _fetch(_fetch_start_ring() + [goal], Episode(start={"object": "start"}, legs=[
        Leg(60, "move", {"object": "goal"}), Leg(140, "dwell", {"object": "goal"})]))


def fp_to_back_left() -> SketchSpec:
    return _fetch_push_to((1.2, 0.95))


def fp_to_front_right() -> SketchSpec:
    return _fetch_push_to((1.45, 0.55))


def fp_strip() -> SketchSpec:
    """The block anywhere in a 10 x 40 cm strip along the table's near edge (a region, like the paper's box)."""
    return _fetch([Region("box", (1.15, 0.75, 0.425), (0.05, 0.2, 0.05), group="object", id="strip")])


DRAWINGS: list[Drawing] = [
    Drawing("pm-wave", "point-mass", "open curve", "a zigzag wave, 24 wide", pm_wave),
    Drawing("pm-heart", "point-mass", "closed curve", "a heart outline", pm_heart),
    Drawing("pm-letter-s", "point-mass", "glyph", "the letter S in one stroke", pm_letter_s),
    Drawing("pm-letter-t", "point-mass", "glyph", "the letter T: bar and stem, equal weights", pm_letter_t),
    Drawing("pm-triangle", "point-mass", "region", "a filled triangle", pm_triangle),
    Drawing("pm-ring", "point-mass", "ring", "a filled annulus (radii 6-9) off the start", pm_ring),
    Drawing("pm-blobs-75-25", "point-mass", "blobs", "two blobs weighted 75/25", pm_blobs_75_25),
    Drawing("pm-three-blobs", "point-mass", "blobs", "three blobs weighted 50/30/20", pm_three_blobs),
    Drawing("pd-circle-flat", "pusher-draw", "closed curve", "horizontal circle, r 15 cm", pd_circle_flat),
    Drawing("pd-circle-upright", "pusher-draw", "closed curve", "vertical circle facing the arm, r 15 cm",
            pd_circle_upright),
    Drawing("pd-ellipse-tilted", "pusher-draw", "closed curve", "ellipse in a plane tilted 45 degrees",
            pd_ellipse_tilted),
    Drawing("pd-square-upright", "pusher-draw", "closed curve", "30 cm square outline in a vertical plane",
            pd_square_upright),
    Drawing("pd-line", "pusher-draw", "open curve", "a straight rising segment, 58 cm", pd_line),
    Drawing("pd-wave", "pusher-draw", "open curve", "a wave in a vertical plane", pd_wave),
    Drawing("pd-helix", "pusher-draw", "open curve", "a two-turn helix, r 12 cm, 40 cm tall", pd_helix),
    Drawing("pd-spiral-flat", "pusher-draw", "open curve", "a two-turn flat spiral, r 3-18 cm", pd_spiral_flat),
    Drawing("pd-letter-z", "pusher-draw", "glyph", "the letter Z in a vertical plane", pd_letter_z),
    Drawing("pd-box", "pusher-draw", "region", "a filled 16 x 30 x 20 cm box", pd_box),
    Drawing("pd-ball", "pusher-draw", "region", "a filled ball, r 10 cm", pd_ball),
    Drawing("pp-push-left", "pusher-push", "episode", "push the object to (0.2, -0.25)", pp_push_left),
    Drawing("pp-push-toward-arm", "pusher-push", "episode", "push the object to (0.5, -0.5), toward the arm",
            pp_push_toward_arm),
    Drawing("fp-to-back-left", "fetch-push", "episode", "push the block to (1.2, 0.95)", fp_to_back_left),
    Drawing("fp-to-front-right", "fetch-push", "episode", "push the block to (1.45, 0.55)", fp_to_front_right),
    Drawing("fp-strip", "fetch-push", "region", "the block anywhere in a strip along the near edge", fp_strip),
]
BY_NAME = {d.name: d for d in DRAWINGS}


def export_targets(folder: Path, drawings: list[Drawing], seed: int = 0) -> list[Path]:
    return [drawing_target(d, seed).save(folder / f"{d.name}.npz") for d in drawings]


def matched(env: str, row: dict) -> bool:
    """The issue's goal for one evaluation: precision and recall >= 0.9 on point-mass; elsewhere precision >= 0.9
    and recall >= 0.85 (Pusher Draw's goal, its thin curves' recall saturating below the point-mass's)."""
    return row["precision"] >= 0.9 and row["recall"] >= (0.9 if env == "point-mass" else 0.85)


def train_and_evaluate(drawing: Drawing, seed: int, minutes: float | None, runs_dir: str, smoke: bool,
                       settings: dict | None = None, env_steps: int | None = None) -> dict:
    """One run of the default `fast` preset on the drawing, as `smm-studio train --target DRAWING.npz --seed S
    --minutes M [--set KEY=VALUE ...]` builds it, then `smm-studio eval`'s evaluation of its last policy."""
    from match_quality import EVAL_EPISODES, evaluate

    from smm_studio.fmax.presets import preset_config
    from smm_studio.fmax.trainer import Trainer
    from smm_studio.runs import RunStore
    from smm_studio.runs.store import create_run

    target = drawing_target(drawing, seed)
    overrides = dict(divergence="rkl", seed=seed, target_name=drawing.name, horizon=target.horizon, minutes=minutes,
                     env_steps=env_steps) | (settings or {})  # as `train --set`: a setting overrides any of these
    if smoke:  # a budget, not hyperparameters (as match_quality.py's): short episodes, two evaluations
        overrides |= dict(minutes=None, env_steps=800, horizon=20, warmup_steps=200, steps_per_iter=200, num_envs=4,
                          eval_every_steps=400, initial_disc_updates=2, sac_updates_per_iter=2, eval_episodes=4,
                          checkpoint_every_s=1e9)
    config = preset_config("fast", drawing.env, **overrides)
    run = create_run(RunStore(runs_dir), config.to_json(), target)
    Trainer(run).train()
    rows = run.metrics()
    first = next((r for r in rows if matched(drawing.env, r)), None)
    final = evaluate(run.path, 4 if smoke else EVAL_EPISODES, 1)
    return {"drawing": drawing.name, "env": drawing.env, "kind": drawing.kind, "seed": seed, "settings": settings or {},
            "budget": f"{minutes:g} min" if config.env_steps is None else f"{config.env_steps:,} env steps",
            "env_steps": rows[-1]["env_steps"] if rows else 0, "wall_s": rows[-1]["wall_s"] if rows else 0.0,
            "match_first_s": first and first["wall_s"], "match_first_env_steps": first and first["env_steps"],
            "matched_at_end": matched(drawing.env, final), "eval": final,
            "curve": [{k: r[k] for k in ("env_steps", "wall_s", "precision", "recall", "mass_tv", "mass_tv_floor")}
                      for r in rows]}


def share_gap(result: dict) -> float | None:
    """The largest gap between a stroke's share of the policy's states and its weight; None without strokes or
    with a single stroke (its share is 1 whenever any state is on the drawing)."""
    e = result["eval"]
    if len(e.get("stroke_weights", {})) < 2:
        return None
    return max(abs(e["stroke_shares"][name] - weight) for name, weight in e["stroke_weights"].items())


def table(results: list[dict]) -> str:
    lines = ["| drawing | env | seed, budget | env steps | first match | P / R at the end | mass TV (floor) "
             "| worst stroke share gap |", "|---|---|---|---|---|---|---|---|"]
    for r in results:
        e, gap = r["eval"], share_gap(r)
        first = "never" if r["match_first_s"] is None else \
            f"{r['match_first_s']:.0f} s ({r['match_first_env_steps'] / 1000:.0f}k)"
        lines.append(f"| {r['drawing']} | {r['env']} | {r['seed']}, {r['budget']} | {r['env_steps']:,} "
                     f"| {first} | {e['precision']:.2f} / {e['recall']:.2f} | {e['mass_tv']:.2f} "
                     f"({e['mass_tv_floor']:.2f}) | {'-' if gap is None else f'{gap:.2f}'} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--envs", nargs="+", default=None, help="only these envs' drawings")
    parser.add_argument("--drawings", nargs="+", default=None, help="only these drawings (by name)")
    parser.add_argument("--list", action="store_true", help="list the drawings and exit")
    parser.add_argument("--export-targets", type=Path, metavar="DIR", help="write each drawing's target .npz and exit")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0], help="seeds of the runs and their drawings")
    budget = parser.add_mutually_exclusive_group()
    budget.add_argument("--minutes", type=float, default=None, help="training budget of every run (default 5)")
    budget.add_argument("--env-steps", type=int, default=None,
                        help="an env-step budget instead: compares settings fairly on a machine shared with other work")
    parser.add_argument("--runs-dir", type=Path, default=None, help="keep the run folders here (default: a temp dir)")
    parser.add_argument("--json", action="store_true", help="end with one JSON line of every figure")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="settings",
                        help="a TrainConfig override for every run, as `train --set` (repeatable)")
    parser.add_argument("--smoke", action="store_true",
                        help="tiny env-step budgets on the first drawing of each env (unless --drawings): only "
                             "checks that it runs")
    args = parser.parse_args(argv)
    settings = checked_settings(parser, "--set", args.settings,
                                [(None, env) for env in sorted({d.env for d in DRAWINGS}) if args.envs is None
                                 or env in args.envs])
    unknown = [n for n in args.drawings or [] if n not in BY_NAME]
    if unknown:
        parser.error(f"unknown drawings {unknown}; see --list")
    if args.env_steps is None and args.minutes is None:
        args.minutes = 5.0
    if args.minutes is not None and not args.minutes > 0:
        parser.error(f"--minutes must be > 0, got {args.minutes}")
    if args.env_steps is not None and args.env_steps < 1:
        parser.error(f"--env-steps must be >= 1, got {args.env_steps}")
    chosen = [d for d in DRAWINGS if (args.envs is None or d.env in args.envs)
              and (args.drawings is None or d.name in args.drawings)]
    if args.list:
        for d in chosen:
            print(f"{d.name:20s} {d.env:12s} {d.kind:13s} {d.description}")
        return 0
    if args.export_targets is not None:
        for path in export_targets(args.export_targets, chosen, args.seeds[0]):
            print(path)
        return 0
    if args.smoke and args.drawings is None:
        chosen = [next(d for d in chosen if d.env == env) for env in dict.fromkeys(d.env for d in chosen)]
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for drawing in chosen:
            for seed in args.seeds:
                result = train_and_evaluate(drawing, seed, args.minutes, str(args.runs_dir or tmp), args.smoke,
                                            settings, args.env_steps)
                results.append(result)
                e = result["eval"]
                print(f"{drawing.name} seed {seed}: {result['env_steps']} env steps; precision {e['precision']:.3f}, "
                      f"recall {e['recall']:.3f}, mass TV {e['mass_tv']:.3f} (floor {e['mass_tv_floor']:.3f})",
                      flush=True)
    print(table(results), flush=True)
    if args.json:
        print(json.dumps({"runs": results}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
