"""The command-line reference, generated from smm_studio.cli's argparse parser (an mkdocs hook).

A page writes `{{ cli reference }}`; every subcommand (nested ones included), its usage, description, options with
their defaults and its epilog come from `build_parser()`, so a new subcommand or option appears without touching
the docs, and a removed one disappears.
"""

from __future__ import annotations

import argparse
import re

PLACEHOLDER = re.compile(r"(?<!`)\{\{\s*cli reference\s*\}\}")


def _subcommands(parser: argparse.ArgumentParser):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {choice.dest: choice.help for choice in action._choices_actions}
            for name, sub in action.choices.items():
                yield name, helps.get(name), sub


def _escape(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _option_rows(parser: argparse.ArgumentParser) -> list[str]:
    rows = []
    for action in parser._actions:
        if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)) or action.help == argparse.SUPPRESS:
            continue
        if action.option_strings:
            flags = ", ".join(f"`{flag}`" for flag in action.option_strings)
            if action.nargs != 0:
                metavar = action.metavar or (action.dest.upper() if not action.choices else None)
                if metavar:
                    flags += f" `{metavar if isinstance(metavar, str) else ' '.join(metavar)}`"
        else:
            flags = f"`{action.metavar or action.dest}`"
        help_text = (action.help or "") % {"default": action.default, "prog": parser.prog} if action.help else ""
        if action.choices and not isinstance(action.choices, dict):
            help_text += " (one of: " + ", ".join(f"`{c}`" for c in action.choices) + ")"
        shown_default = action.default not in (None, False, argparse.SUPPRESS, []) and "default" not in help_text
        if shown_default and action.nargs != 0:
            help_text += f" (default: `{action.default}`)"
        rows.append(f"| {flags} | {_escape(help_text)} |")
    return rows


def _section(name: str, summary: str | None, parser: argparse.ArgumentParser, depth: int) -> list[str]:
    out = [f"{'#' * depth} `{parser.prog}`", ""]
    if summary:
        out += [summary[0].upper() + summary[1:] + ("" if summary.endswith(".") else "."), ""]
    if parser.description and parser.description != summary:
        out += [parser.description.strip(), ""]
    usage = parser.format_usage().strip()
    out += ["```text", usage[len("usage: "):] if usage.startswith("usage: ") else usage, "```", ""]
    rows = _option_rows(parser)
    if rows:
        out += ["| argument | meaning |", "|---|---|", *rows, ""]
    if parser.epilog:
        out += [parser.epilog.strip(), ""]
    for sub_name, sub_help, sub in _subcommands(parser):
        out += _section(sub_name, sub_help, sub, depth + 1)
    return out


def reference() -> str:
    from smm_studio.cli import build_parser

    parser = build_parser()
    out = []
    for name, summary, sub in _subcommands(parser):
        out += _section(name, summary, sub, 2)
    return "\n".join(out)


def on_page_markdown(markdown, page, config, files):  # mkdocs hook
    if PLACEHOLDER.search(markdown):
        return PLACEHOLDER.sub(lambda _: reference(), markdown)
    return markdown
