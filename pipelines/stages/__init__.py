"""The generation stages, in the order `recon-grasp generate` runs them."""

from __future__ import annotations

import difflib

from pipelines.engine.stage import Stage
from pipelines.errors import BadInput
from pipelines.stages.grasps import GRASPS
from pipelines.stages.meshes import MESHES
from pipelines.stages.views import VIEWS

GENERATION_STAGES: dict[str, Stage] = {s.name: s for s in (MESHES, VIEWS, GRASPS)}


def select_stages(name: str | None) -> list[Stage]:
    """All generation stages in order, or the one named after the stages it needs (no-ops when complete)."""
    if name is None:
        return list(GENERATION_STAGES.values())
    if name not in GENERATION_STAGES:
        near = difflib.get_close_matches(name, list(GENERATION_STAGES), n=1)
        hint = f"; did you mean '{near[0]}'?" if near else ""
        raise BadInput(f"unknown stage {name!r}{hint} (stages: {', '.join(GENERATION_STAGES)})")
    needed = {name}
    for stage in reversed(GENERATION_STAGES.values()):  # stages only need earlier ones
        if stage.name in needed:
            needed.update(stage.requires)
    return [s for s in GENERATION_STAGES.values() if s.name in needed]
