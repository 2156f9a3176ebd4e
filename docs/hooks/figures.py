"""Figures and lists drawn from the code when the site is built (an mkdocs hook), so they cannot drift from it.

`{{ divergence list }}` on a page: every `--divergence` id with its one-line description (`DIVERGENCE_LABELS`).
`{{ env specs }}`: every env's matched features with their reachable bounds, dimensions, horizon, match radius and
default target (`EnvSpec`).

`reward-shapes.png`: every divergence's reward r(l) as a run trains on it, the curves the studio's Runs panel draws
beside the divergence (`smm_studio.studio.runs_panel.reward_curve`: the logit bounded where the divergence's preset
bounds it). The file is generated into the build, not kept in docs/.
"""

from __future__ import annotations

import io
import re

from mkdocs.structure.files import File

REWARD_SHAPES = "reward-shapes.png"
DIVERGENCE_LIST = re.compile(r"(?<!`)\{\{\s*divergence list\s*\}\}")
ENV_SPECS = re.compile(r"(?<!`)\{\{\s*env specs\s*\}\}")


def divergence_list() -> str:
    from smm_studio.fmax.divergence_labels import DIVERGENCE_LABELS

    return "\n".join(f"- `{name}`: {label}" for name, label in DIVERGENCE_LABELS.items())


def reward_shapes_png() -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from smm_studio.fmax.divergence_labels import DIVERGENCE_NAMES
    from smm_studio.studio.runs_panel import LOGITS, reward_curve

    fig, ax = plt.subplots(figsize=(7.0, 4.0), dpi=100)
    for name in DIVERGENCE_NAMES:
        ax.plot(LOGITS, reward_curve(name), label=name, linewidth=1.6)
    ax.axhline(0.0, color="0.7", linewidth=0.8)
    ax.axvline(0.0, color="0.7", linewidth=0.8)
    ax.set_xlabel("discriminator logit l = log p_target / p_policy (estimated)")
    ax.set_ylabel("reward r(l), clipped to [-10, 10]")
    ax.set_ylim(-10.5, 10.5)
    ax.legend(ncol=2, fontsize=8, frameon=False)
    fig.tight_layout()
    out = io.BytesIO()
    fig.savefig(out, format="png")
    plt.close(fig)
    return out.getvalue()


def on_files(files, config):  # mkdocs hook
    files.append(File.generated(config, REWARD_SHAPES, content=reward_shapes_png()))
    return files


def env_specs() -> str:
    from smm_studio.envs import ENV_NAMES, get_spec

    rows = ["| `--env` | matched features: reachable bounds | obs, action dims | default horizon | match radius | "
            "default target |", "|---|---|---|---|---|---|"]
    for name in ENV_NAMES:
        spec = get_spec(name)
        features = "<br>".join(f"`{f}` [{lo:g}, {hi:g}]"
                               for f, lo, hi in zip(spec.feature_names, spec.feature_low, spec.feature_high))
        rows.append(f"| `{name}` | {features} | {spec.obs_dim}, {spec.act_dim} | {spec.default_horizon} | "
                    f"{spec.metric_radius:g} | `{spec.default_target}` |")
    return "\n".join(rows)


def on_page_markdown(markdown, page, config, files):  # mkdocs hook
    markdown = DIVERGENCE_LIST.sub(lambda _: divergence_list(), markdown)
    return ENV_SPECS.sub(lambda _: env_specs(), markdown)
