"""The sketch editor model without viser: clicks add strokes, edits are undo steps, a drag is one undo step."""

import numpy as np
import pytest

from smm_studio import UserError
from smm_studio.sketch import Curve, Region, SketchSpec
from smm_studio.studio.sketch_editor import NO_STROKE, SketchEditor, StrokeSettings

SETTINGS = StrokeSettings(radius=0.2, size=(1.0, 1.0, 1.0))


def drawn(points, **settings) -> SketchEditor:
    editor = SketchEditor("point-mass")
    for p in points:
        editor.edit(lambda: editor.add_at("curve", "position", np.array(p), StrokeSettings(**settings)))
    return editor


def test_clicks_extend_the_selected_curve_and_each_is_one_undo_step():
    editor = drawn([(0, 0, 0), (1, 0, 0), (2, 1, 0)], radius=0.2)
    (curve,) = editor.spec.strokes
    assert isinstance(curve, Curve) and curve.radius == 0.2 and curve.id == "c1"
    assert len(curve.points) == 3 and editor.selected == 0 and editor.selected_point == 2
    assert len(editor.undo_stack) == 3
    assert editor.undo() and len(editor.spec.strokes[0].points) == 2
    assert editor.redo() and len(editor.spec.strokes[0].points) == 3
    assert not editor.redo()  # nothing left to redo


def test_an_edit_that_changes_nothing_is_no_undo_step_and_a_drag_is_one():
    editor = drawn([(0, 0, 0), (1, 0, 0)])
    steps = len(editor.undo_stack)
    assert not editor.edit(lambda: None) and len(editor.undo_stack) == steps
    editor.select(0, 1)
    for k, x in enumerate((1.5, 2.0, 2.5)):  # three gizmo updates of one drag
        editor.edit(lambda: editor.move_selected(np.array([x, 3.0, 0.0])), continues=k > 0)
    assert len(editor.undo_stack) == steps + 1 and editor.spec.strokes[0].points[1][:2] == (2.5, 3.0)
    editor.undo()
    assert editor.spec.strokes[0].points[1][:2] == (1.0, 0.0)  # back to before the whole drag


def test_polygon_clicks_add_vertices_and_pick_finds_the_nearest_handle():
    editor = SketchEditor("point-mass")
    polygon = StrokeSettings(shape="polygon", size=(0.0, 0.0, 1.0))
    for p in [(0, 0, 0), (4, 0, 0), (0, 4, 0)]:
        editor.edit(lambda: editor.add_at("region", "position", np.array(p), polygon))
    (region,) = editor.spec.strokes
    assert isinstance(region, Region) and region.vertices == [(0, 0), (4, 0), (0, 4)]
    down = np.array([0.0, 0.0, -1.0])
    assert editor.pick(np.array([4.05, 0.0, 10.0]), down, within=0.1) == (0, 1)
    assert editor.pick(np.array([2.0, 2.0, 10.0]), down, within=0.1) is None
    assert editor.point_selected()
    editor.edit(editor.delete_point)
    assert len(region.vertices) == 2 and not editor.point_selected()


def test_reset_loads_a_spec_for_this_env_and_clears_history():
    editor = drawn([(0, 0, 0), (1, 0, 0)])
    spec = SketchSpec("pusher-draw", strokes=[Curve([(1.0, 2.0, 0.0), (3.0, 4.0, 0.0)])])
    editor.reset("point-mass", {"position": 0.0}, spec)
    assert editor.spec.env == "point-mass" and editor.spec.heights == {"position": 0.0}
    assert not editor.undo_stack and editor.selected is None
    assert editor.stroke_labels()[0] == NO_STROKE and len(editor.stroke_labels()) == 2
    assert editor.samples(("x", "y")).shape == (editor.spec.samples, 2)
    editor.edit(editor.clear)
    with pytest.raises(UserError):
        editor.samples(("x", "y"))
