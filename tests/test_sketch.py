"""Sketch specs -> samples: exact behaviour on the paper's joint targets, and fuzzing for 'samples or UserError'."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from smm_studio import UserError
from smm_studio.sketch import (
    Blob,
    Curve,
    Episode,
    Leg,
    Region,
    Ring,
    SketchSpec,
    catmull_rom,
    feature_groups,
    sample_sketch,
    sketch_to_samples,
)
from smm_studio.targets import MAX_SAMPLES

XY = ("x", "y")
FETCH = ("object_x", "object_y", "gripper_x", "gripper_y")
PUSHER = ("tip_x", "tip_y", "tip_z", "object_x", "object_y")


def samples(spec: SketchSpec, names=XY, seed: int = 0) -> np.ndarray:
    return sketch_to_samples(spec, names, np.random.default_rng(seed))


def test_feature_groups_split_by_prefix():
    assert [(g.name, g.axes, g.columns) for g in feature_groups(XY)] == [("", "xy", (0, 1))]
    groups = feature_groups(PUSHER)
    assert [(g.name, g.axes, g.columns) for g in groups] == [("tip", "xyz", (0, 1, 2)), ("object", "xy", (3, 4))]


def test_catmull_rom_passes_through_control_points():
    p = np.array([[0.0, 0], [1, 2], [3, 1], [4, 4]])
    line = catmull_rom(p, closed=False, per_segment=8)
    for q in p:
        assert np.min(np.linalg.norm(line - q, axis=1)) < 1e-12
    closed = catmull_rom(p, closed=True, per_segment=8)
    np.testing.assert_allclose(closed[0], closed[-1])


def test_curve_samples_lie_in_its_tube():
    spec = SketchSpec("point-mass", samples=2000, strokes=[Curve([(0, 0, 0), (10, 0, 0)], radius=0.5)])
    s = samples(spec)
    assert s.shape == (2000, 2)
    assert np.abs(s[:, 1]).max() <= 0.5 + 1e-9
    assert -0.5 <= s[:, 0].min() < 0.5 and 9.5 < s[:, 0].max() <= 10.5


def test_weights_split_the_sample_count():
    spec = SketchSpec("point-mass", samples=1000, strokes=[
        Blob((-20, 0, 0), 0.1, weight=3.0), Blob((20, 0, 0), 0.1, weight=1.0)])
    s = samples(spec)
    assert (s[:, 0] < 0).sum() == 750


def test_each_sample_is_labelled_with_its_stroke():
    spec = SketchSpec("point-mass", samples=1000, strokes=[
        Blob((-20, 0, 0), 0.1, weight=3.0, id="left"), Region("box", (0, 0, 0), (1, 1, 1), subtract=True),
        Curve([(20, -5, 0), (20, 5, 0)], radius=0.1)])
    drawn = sample_sketch(spec, XY, np.random.default_rng(0))
    assert drawn.stroke_names == ("left", "2")  # ids, else the stroke's index; a subtraction draws no samples
    np.testing.assert_array_equal(drawn.stroke_labels == 0, drawn.samples[:, 0] < 0)
    assert (drawn.stroke_labels == 0).sum() == 750
    np.testing.assert_array_equal(drawn.samples, samples(spec))  # labelling leaves the samples as they were


def test_coupled_sketches_have_no_stroke_labels():
    spec = SketchSpec("fetch-push", samples=500, heights={"object": 0.425, "gripper": 0.435}, strokes=[
        Blob((1.3, 0.75, 0.425), 0.01, group="object")], couplings=[Ring("gripper", "object", 0.04, 0.06)])
    drawn = sample_sketch(spec, FETCH, np.random.default_rng(0))
    assert drawn.stroke_names is None and drawn.stroke_labels is None


def test_subtraction_carves_regions_but_not_blobs():
    spec = SketchSpec("point-mass", samples=3000, strokes=[
        Region("box", (0, 0, 0), (5, 5, 1)),
        Region("sphere", (0, 0, 0), (2, 0, 0), subtract=True),
        Blob((0, 0, 0), 0.01, weight=0.1),
    ])
    s = samples(spec)
    r = np.linalg.norm(s, axis=1)
    assert ((r > 2) | (r < 0.1)).all() and (r < 0.1).sum() > 0
    assert np.abs(s).max() <= 5


def test_fetch_push_ring_coupling_matches_the_script():
    spec = SketchSpec("fetch-push", samples=5000, strokes=[
        Region("box", (1.32, 0.75, 0), (0.175, 0.25, 0.1), group="object"),
        Region("cylinder", (1.34, 0.75, 0), (0.08, 0, 0.1), group="object", subtract=True),
    ], couplings=[Ring("gripper", "object", 0.04, 0.06)])
    s = samples(spec, FETCH)
    gap = np.linalg.norm(s[:, 2:] - s[:, :2], axis=1)
    assert gap.min() >= 0.04 - 1e-9 and gap.max() <= 0.06 + 1e-9
    assert np.linalg.norm(s[:, :2] - [1.34, 0.75], axis=1).min() > 0.08


def pusher_push_spec() -> SketchSpec:
    return SketchSpec("pusher-push", samples=2000, heights={"object": -0.275}, strokes=[
        Blob((0.821, -0.6, 0.0), 0.0, group="tip", id="A"),
        Region("box", (0.45, -0.2, 0), (0.2, 0.15, 0.1), group="object", id="O"),
        Region("sphere", (0.45, -0.05, 0), (0.17, 0, 0), group="object", subtract=True, id="hole"),
        Blob((0.45, -0.05, 0), 0.02, group="object", id="C"),
    ], couplings=[Episode(start={"tip": "A", "object": "O"}, legs=[
        Leg(50, "move", {"tip": "@object"}), Leg(50, "dwell", {"object": "C", "tip": "@object"})])])


def test_pusher_push_episodes_approach_then_dwell():
    s = samples(pusher_push_spec(), PUSHER).reshape(20, 100, 5)
    np.testing.assert_allclose(s[:, 0, :3], np.tile([0.821, -0.6, 0.0], (20, 1)))
    np.testing.assert_allclose(s[:, 49, :2], s[:, 49, 3:])  # the tip has reached the object
    np.testing.assert_allclose(s[:, 49, 2], -0.275)  # at the object's height
    assert (s[:, :50, 3:] == s[:, :1, 3:]).all()  # the object waits during the approach
    np.testing.assert_allclose(s[:, 50:, :2], s[:, 50:, 3:])  # tip and object dwell together
    assert np.abs(s[:, 50:, 3:] - [0.45, -0.05]).max() < 0.15


def test_guided_pusher_push_template_has_a_push_leg():
    from smm_studio.sketch.templates import env_templates

    spec = env_templates("pusher-push")["guided (push leg)"]()
    spec.samples = 20 * 140
    s = samples(spec, PUSHER).reshape(20, 140, 5)
    start, goal = s[:, 49, 3:], s[:, 89, 3:]
    np.testing.assert_allclose(s[:, 50:, :2], s[:, 50:, 3:])  # the tip stays with the object from here on
    assert (s[:, :50, 3:] == s[:, :1, 3:]).all()  # the object waits during the approach
    # During the push the object goes in a straight line, evenly, from where it was to a point of C.
    w = np.linspace(0, 1, 40)[None, :, None]
    np.testing.assert_allclose(s[:, 50:90, 3:], start[:, None] + w * (goal - start)[:, None], atol=1e-9)
    assert np.linalg.norm(goal - [0.45, -0.05], axis=1).max() < 0.1
    assert np.linalg.norm(start - [0.45, -0.05], axis=1).min() > 0.17


def test_each_env_offers_the_templates_its_spec_names_each_for_itself():
    from smm_studio.envs import ENV_NAMES, get_spec
    from smm_studio.sketch.templates import TEMPLATES, env_templates

    offered = {env: env_templates(env) for env in ENV_NAMES}
    assert {env: tuple(t) for env, t in offered.items() if t} == {
        "pusher-push": ("paper's target", "guided (push leg)"), "fetch-push": ("paper's target",)}
    assert {name for env in ENV_NAMES for name in get_spec(env).sketch_templates} == set(TEMPLATES)
    for env, templates in offered.items():
        for build in templates.values():
            spec = build()
            assert spec.env == env
            spec.validate()


def test_spec_round_trips_through_json():
    spec = pusher_push_spec()
    assert SketchSpec.from_json(spec.to_json()) == spec


@pytest.mark.parametrize("spec, message", [
    (SketchSpec("point-mass", strokes=[Curve([(1, 2, 0)])]), "at least 2"),
    (SketchSpec("point-mass", strokes=[Curve([(1, 2, 0), (1, 2, 5)])]), "zero length"),
    (SketchSpec("point-mass", strokes=[Region("box", (0, 0, 0), (1, 0, 1))]), "zero volume"),
    (SketchSpec("point-mass", strokes=[Region("polygon", (0, 0, 0), (0, 0, 1), [(0, 0), (1, 1), (2, 2)])]),
     "no volume"),
    (SketchSpec("point-mass", strokes=[Region("box", (0, 0, 0), (1, 1, 1)),
                                       Region("sphere", (0, 0, 0), (5, 0, 0), subtract=True)]), "nothing is left"),
    (SketchSpec("point-mass", samples=0, strokes=[Blob((0, 0, 0))]), "sample count"),
    (SketchSpec("point-mass", samples=MAX_SAMPLES + 1, strokes=[Blob((0, 0, 0))]), "sample count"),
    (SketchSpec("point-mass"), "nothing is drawn"),
    (SketchSpec("fetch-push", strokes=[Blob((0, 0, 0), group="object")]), "nothing is drawn for gripper"),
    (SketchSpec("point-mass", strokes=[Blob((0, 0, 0), group="tip")]), "feature groups"),
])
def test_bad_specs_raise_user_errors(spec, message):
    names = FETCH if spec.env == "fetch-push" else XY
    with pytest.raises(UserError, match=message):
        samples(spec, names)


@pytest.mark.parametrize("text", ["", "[]", "{", '{"env": 3}', '{"env": "x", "strokes": [{"kind": "spline"}]}',
                                  '{"env": "x", "strokes": [{"kind": "curve", "points": [[1, 2]]}]}',
                                  '{"env": "x", "samples": 1e999}', '{"env": "x", "version": 7}'])
def test_malformed_json_raises_user_error(text):
    with pytest.raises(UserError):
        SketchSpec.from_json(text)


# --- fuzzing --------------------------------------------------------------------------------------------------------



def mostly(good, *bad):
    """`good` about nine times in ten, so most fuzzed specs get past validation and reach the samplers."""
    return st.tuples(st.integers(0, 9), good, st.sampled_from(bad)).map(lambda t: t[1] if t[0] else t[2])


coord = mostly(st.floats(-50, 50), 0.0, 1e7, -1e300, float("nan"), float("inf"))
size = mostly(st.floats(0, 20), 0.0, -1.0, 1e-9, float("nan"))
vec3 = st.tuples(coord, coord, coord)
group = st.sampled_from(["", "tip", "object", "gripper", "nope"])
ident = st.sampled_from(["", "a", "b", "c"])
weight = mostly(st.floats(0, 5), -1.0, 0.0, float("nan"))

curves = st.builds(Curve, points=st.lists(vec3, max_size=6), closed=st.booleans(), radius=size, weight=weight,
                   group=group, id=ident)
regions = st.builds(Region, shape=st.sampled_from(["box", "sphere", "cylinder", "polygon", "torus"]), center=vec3,
                    size=st.tuples(size, size, size), vertices=st.lists(st.tuples(coord, coord), max_size=6),
                    subtract=st.booleans(), weight=weight, group=group, id=ident)
blobs = st.builds(Blob, mean=vec3, std=size, weight=weight, group=group, id=ident)
refs = st.dictionaries(group, st.one_of(ident, st.sampled_from(["@tip", "@object", "@gripper", "@", "@nope"])),
                       max_size=3)
legs = st.builds(Leg, steps=st.integers(-2, 60), mode=st.sampled_from(["move", "dwell", "jump"]), to=refs)
couplings = st.one_of(
    st.builds(Ring, group=group, anchor=group, r_min=size, r_max=size),
    st.builds(Episode, start=refs, legs=st.lists(legs, max_size=3)),
)
specs = st.builds(SketchSpec, env=st.just("any"), samples=mostly(st.integers(10, 3000), -5, 0, 9, MAX_SAMPLES + 1),
                  strokes=st.lists(st.one_of(curves, regions, blobs), max_size=5),
                  couplings=st.lists(couplings, max_size=2),
                  heights=st.dictionaries(group, coord, max_size=2))
feature_sets = st.sampled_from([XY, FETCH, PUSHER, ("tip_x", "tip_y", "tip_z")])


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(spec=specs, names=feature_sets, seed=st.integers(0, 2**32 - 1))
def test_any_spec_gives_finite_samples_or_user_error(spec, names, seed):
    try:
        out = sketch_to_samples(spec, names, np.random.default_rng(seed))
    except UserError:
        return
    assert out.shape == (spec.samples, len(names))
    assert np.isfinite(out).all()


json_values = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-10, 10), st.floats(allow_nan=False), st.text(max_size=5)),
    lambda children: st.one_of(st.lists(children, max_size=4), st.dictionaries(st.text(max_size=8), children,
                                                                              max_size=4)),
    max_leaves=20,
)


@settings(max_examples=200, deadline=None)
@given(data=json_values)
def test_any_json_parses_or_raises_user_error(data):
    try:
        spec = SketchSpec.from_json(json.dumps(data))
    except UserError:
        return
    assert SketchSpec.from_json(spec.to_json()) == spec


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(spec=specs)
def test_parsed_specs_round_trip(spec):
    try:
        parsed = SketchSpec.from_json(spec.to_json())
    except UserError:
        return
    assert SketchSpec.from_json(parsed.to_json()) == parsed


# Well-formed planar sketches: these reach the samplers (degenerate geometry still allowed).
plain = st.floats(-30, 30)
plain_size = st.floats(0, 10)
plain_specs = st.builds(
    SketchSpec, env=st.just("point-mass"), samples=st.integers(10, 2000),
    strokes=st.lists(st.one_of(
        st.builds(Curve, points=st.lists(st.tuples(plain, plain, plain), min_size=2, max_size=5),
                  closed=st.booleans(), radius=plain_size, weight=st.floats(0, 3)),
        st.builds(Region, shape=st.sampled_from(["box", "sphere", "cylinder", "polygon"]),
                  center=st.tuples(plain, plain, plain), size=st.tuples(plain_size, plain_size, plain_size),
                  vertices=st.lists(st.tuples(plain, plain), min_size=3, max_size=6), subtract=st.booleans(),
                  weight=st.floats(0, 3)),
        st.builds(Blob, mean=st.tuples(plain, plain, plain), std=plain_size, weight=st.floats(0, 3)),
    ), min_size=1, max_size=4),
)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(spec=plain_specs, seed=st.integers(0, 2**32 - 1))
def test_planar_sketches_give_finite_samples_or_user_error(spec, seed):
    test_any_spec_gives_finite_samples_or_user_error.hypothesis.inner_test(spec, XY, seed)


def test_validate_reads_python_built_specs_with_the_json_readers():
    """One set of readers: tuples and numpy numbers as Python builds them, limits on coordinates, and the same
    error for a bad field whether it came from JSON or from Python."""
    spec = SketchSpec("point-mass", samples=np.int64(500),
                      strokes=[Curve([(0.0, 0.0, 0.0), np.array([1.0, 2.0, 0.0])], radius=np.float32(0.1))])
    spec.validate()
    assert SketchSpec.from_dict(spec.to_dict()).strokes[0].points[1] == (1.0, 2.0, 0.0)  # tuples read back too
    far = SketchSpec("point-mass", strokes=[Blob((2e6, 0.0, 0.0))])
    with pytest.raises(UserError, match=r"blob 0 mean must be between -1e\+06 and 1e\+06"):
        far.validate()
    with pytest.raises(UserError, match="must be finite"):
        SketchSpec("point-mass", strokes=[Blob((float("nan"), 0.0, 0.0))]).validate()
    with pytest.raises(UserError, match="share the id"):
        SketchSpec("point-mass", strokes=[Blob((0, 0, 0), id="a"), Blob((1, 0, 0), id="a")]).validate()
    with pytest.raises(UserError, match="ties group"):
        SketchSpec("fetch-push", strokes=[Blob((0, 0, 0))], couplings=[Ring("object", "object", 0, 1)]).validate()
    with pytest.raises(UserError, match="at least one leg"):
        SketchSpec("point-mass", strokes=[Blob((0, 0, 0))], couplings=[Episode(start={"": "0"}, legs=[])]).validate()
