"""The browser studio (viser): sketch targets, launch runs, watch them converge. Entry points in `app`."""

from smm_studio.studio.app import StudioApp, build_app, serve

__all__ = ["StudioApp", "build_app", "serve"]
