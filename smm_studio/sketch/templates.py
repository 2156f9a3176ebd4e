"""The paper's joint targets as editable sketches (the studio's starting points for Pusher Push and Fetch Push), and
the guided Pusher Push target. Each env's spec names its own (`EnvSpec.sketch_templates`); `env_templates` gives them
by label."""

from __future__ import annotations

import functools
from typing import Callable

from smm_studio.envs import get_spec
from smm_studio.sketch.spec import Blob, Episode, Leg, Region, Ring, SketchSpec


def pusher_push(env: str) -> SketchSpec:
    """Per imagined episode: the tip goes from its start A to the object (drawn in a box minus a disc around the
    goal), then tip and object dwell at the goal C (targets/pusher_push.py as strokes)."""
    return SketchSpec(env, samples=20_000, heights={"object": -0.275}, strokes=[
        Blob((0.821, -0.5999, -0.000126), 0.0, group="tip", id="A"),
        Region("box", (0.45, -0.2, -0.275), (0.2, 0.15, 0.05), group="object", id="object-start"),
        Region("sphere", (0.45, -0.05, -0.275), (0.17, 0.0, 0.0), subtract=True, group="object", id="near-goal"),
        Blob((0.45, -0.05, -0.275), 0.02, group="object", id="C"),
    ], couplings=[Episode(start={"tip": "A", "object": "object-start"}, legs=[
        Leg(50, "move", {"tip": "@object"}),
        Leg(50, "dwell", {"object": "C", "tip": "@object"}),
    ])])


def pusher_push_guided(env: str) -> SketchSpec:
    """The paper's Pusher Push episode with a push leg between approach and dwell: tip and object move together from
    the object's start to the goal C (targets/pusher_push_guided.py as strokes)."""
    spec = pusher_push(env)
    spec.samples = 28_000
    episode = spec.couplings[0]
    episode.legs.insert(1, Leg(40, "move", {"object": "C", "tip": "@object"}))
    return spec


def fetch_box(env: str) -> SketchSpec:
    """The block anywhere in a box on the table minus a disc around its start; the gripper 4-6 cm from the block
    (targets/fetch_box.py as strokes)."""
    return SketchSpec(env, samples=10_000, heights={"object": 0.425, "gripper": 0.435}, strokes=[
        Region("box", (1.31697, 0.74910, 0.425), (0.175, 0.25, 0.05), group="object", id="table-box"),
        Region("cylinder", (1.34197, 0.74910, 0.425), (0.08, 0.0, 0.05), subtract=True, group="object",
               id="start-disc"),
    ], couplings=[Ring("gripper", "object", 0.04, 0.06)])


TEMPLATES: dict[str, tuple[str, Callable[[str], SketchSpec]]] = {
    "pusher_push": ("paper's target", pusher_push),
    "pusher_push_guided": ("guided (push leg)", pusher_push_guided),
    "fetch_box": ("paper's target", fetch_box),
}
"""Each template by the name an EnvSpec's sketch_templates gives it: its label in the studio and its builder, which
takes the env the sketch is for."""


def env_templates(env: str) -> dict[str, Callable[[], SketchSpec]]:
    """The studio's starting sketches for `env` by label, the paper's first ({} for an env without any)."""
    return {TEMPLATES[name][0]: functools.partial(TEMPLATES[name][1], env) for name in get_spec(env).sketch_templates}
