"""Sketches: strokes drawn in the studio (curves, regions, blobs, couplings) turned into target samples.

Pure functions over numpy; no viser. `SketchSpec` round-trips through JSON and is stored inside a target file
(`Target.sketch`) so a drawn target can be reopened and edited.
"""

from smm_studio.envs.groups import FeatureGroup, feature_groups
from smm_studio.sketch.sample import SketchSamples, sample_sketch, sketch_to_samples
from smm_studio.sketch.shapes import catmull_rom
from smm_studio.sketch.spec import Blob, Curve, Episode, Leg, Region, Ring, SketchSpec

__all__ = [
    "Blob", "Curve", "Episode", "FeatureGroup", "Leg", "Region", "Ring", "SketchSamples", "SketchSpec",
    "catmull_rom", "feature_groups", "sample_sketch", "sketch_to_samples",
]
