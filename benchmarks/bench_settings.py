"""The benchmarks' `--set KEY=VALUE` overrides, parsed and checked before any run starts."""

from __future__ import annotations

import argparse


def checked_settings(parser: argparse.ArgumentParser, option: str, texts: list[str],
                     runs: list[tuple[str | None, str]]) -> dict:
    """`texts` as one settings dict, checked as a new run's overrides for each (target, env) in `runs` (a target of
    None: the env's default) by the check every new run passes; a bad one ends the script with argparse's exit 2,
    naming `option`."""
    from smm_studio.common import UserError
    from smm_studio.fmax.config import parse_setting
    from smm_studio.launch import training_config

    try:
        settings = dict(parse_setting(text) for text in texts)
        for target, env in runs:
            training_config(target, env=env, overrides=settings)
    except UserError as exc:
        parser.error(f"{option}: {exc}")
    return settings
