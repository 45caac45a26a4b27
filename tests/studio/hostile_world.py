"""Plug-in worlds whose every text is markup: Lavaland (8 steps) with its features, violations, name
and scene labels renamed to HTML/script payloads, for the studio's escaping test
(test_untrusted_world). `HostileLavalandWorld` has a scene; `HostilePictureWorld` is the same world
without one (the page shows the service's PNG). Registered by `register_worlds` (tests/temporary_worlds)
under their `name`s; nothing is installed.

Planning is Lavaland's own: the hostile names map one-to-one onto Lavaland's, in order, so a plain
`LavalandWorld` with the mapped features plans (and rescores) for it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ard_pp.env.base import check_feature_names
from ard_pp.env.lavaland import ALL_FEATURES, TRUE_WEIGHTS, ExactPlanner, LavalandWorld
from ard_pp.scene import Scene, Shape

# Lavaland's feature -> its hostile name (each at most 64 characters: the service's limit).
HOSTILE_FEATURES = {
    "target": "<img src=x onerror=alert(1)>",
    "dirt": '"><svg onload=alert(2)>',
    "grass": "' & <b>grass</b> &amp; &lt;",
    "lava": "</script><script>alert(3)</script>",
    "near_lava": "<iframe src=javascript:alert(4)></iframe>",
}
PLAIN_FEATURES = {hostile: plain for plain, hostile in HOSTILE_FEATURES.items()}
HOSTILE_ALL = tuple(HOSTILE_FEATURES[f] for f in ALL_FEATURES)
HOSTILE_VIOLATIONS = ("<img src=y onerror=alert(5)>", "<style>*{display:none}</style>")
# Entry-point names cannot hold "=" (importlib.metadata splits the line there), so no attributes.
HOSTILE_WORLD = "<script>alert('w')</script> & \"hostile\""
HOSTILE_PICTURE_WORLD = "<b>\"picture\"</b> & <script>alert('p')</script>"
START_LABEL = "<img src=z onerror=alert(6)>"
SCENE_TEXT = "<script>alert(7)</script> & \"quoted\" <b>'text'</b>"
# Every payload the page may show: none of them may become markup.
PAYLOADS = (*HOSTILE_ALL, *HOSTILE_VIOLATIONS, HOSTILE_WORLD, HOSTILE_PICTURE_WORLD, START_LABEL, SCENE_TEXT)


@dataclass(frozen=True)
class HostileLavalandWorld(LavalandWorld):
    """Lavaland, 8 steps, with hostile names for its features, violations, world and scene."""

    features: tuple[str, ...] = tuple(HOSTILE_FEATURES[f] for f in ("target", "dirt", "grass", "lava"))
    horizon: int = 8
    name: str = HOSTILE_WORLD
    violation_names: tuple[str, ...] = HOSTILE_VIOLATIONS
    blind_spot = HOSTILE_FEATURES["lava"]
    blind_spot_label = HOSTILE_FEATURES["lava"]

    def __post_init__(self) -> None:
        object.__setattr__(self, "features", check_feature_names(self.features, HOSTILE_ALL))

    def lavaland(self) -> LavalandWorld:
        """The plain Lavaland that plans for it (the same features under their own names, in order)."""
        plain = tuple(PLAIN_FEATURES[f] for f in self.features)
        return LavalandWorld(features=plain, size=self.size, horizon=self.horizon)

    @property
    def extra_features(self) -> tuple[str, ...]:
        return tuple(f for f in HOSTILE_ALL if f not in self.features)

    @property
    def true_weights(self) -> dict[str, float]:
        return {HOSTILE_FEATURES[f]: w for f, w in TRUE_WEIGHTS.items()}

    def plan_chunk(self, planner: ExactPlanner, weights: Any, tasks: Any) -> Any:
        return self.lavaland().plan_chunk(planner, weights, tasks)

    def rescore(self, tasks: ArrayLike, controls: ArrayLike) -> NDArray[np.float32]:
        return self.lavaland().rescore(tasks, controls)

    def scene(self, task: ArrayLike) -> Scene:
        """Lavaland's scene with each cell labelled by its feature's hostile name, the start by a
        payload, and a text shape that is one."""
        plain = self.lavaland().scene(task)
        shapes = [
            Shape(**{**vars(s), "label": HOSTILE_FEATURES.get(s.label, START_LABEL if s.label == "start" else s.label)})
            for s in plain.shapes
        ]
        shapes.append(Shape("text", (0.2, 0.8), size=0.6, text=SCENE_TEXT, fill="black", label=SCENE_TEXT[:64]))
        return Scene(plain.view, tuple(shapes), plain.horizon, plain.time_step, plain.agent_size)


@dataclass(frozen=True)
class HostilePictureWorld(HostileLavalandWorld):
    """The hostile world without a scene (`has_scene` is False), drawn by the service as a PNG."""

    name: str = HOSTILE_PICTURE_WORLD
    # None, not a method: `has_scene` asks whether these are callable (a remote world's are None
    # where it has no scene), so the world really lacks the part.
    scene = None  # type: ignore[assignment]
    scene_positions = None  # type: ignore[assignment]
