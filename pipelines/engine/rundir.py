"""The run directory (README.md, "Run directory"): the frozen config, stage folders, plans, shard files and
logs."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any

from pipelines.config.loader import changed_keys, config_hash, from_dict, to_toml
from pipelines.config.schema import PipelineConfig
from pipelines.errors import ConfigChanged, ConfigError
from recongen.store.records import record_path, shard_path, write_bytes_atomic, write_json_atomic

CONFIG_FILE = "pipeline.toml"


class RunDir:
    def __init__(self, root: Path | str):
        self.root = Path(root)

    @property
    def config_file(self) -> Path:
        return self.root / CONFIG_FILE

    def exists(self) -> bool:
        return self.config_file.is_file()

    def stage_dir(self, stage: str) -> Path:
        return self.root / stage

    def plan_path(self, stage: str) -> Path:
        return self.stage_dir(stage) / "plan.json"

    def shard_path(self, stage: str, index: int) -> Path:
        return shard_path(self.stage_dir(stage), index)

    def record_path(self, stage: str, index: int) -> Path:
        return record_path(self.stage_dir(stage), index)

    @property
    def logs_dir(self) -> Path:
        """The shards' MCAP logs and the run's timings (`pipelines.engine.timings`)."""
        return self.root / "logs"

    def log_path(self, stage: str, index: int) -> Path:
        return self.logs_dir / f"{stage}-{index:05d}.mcap"

    def load_config(self) -> PipelineConfig:
        """The config frozen into the run when it was created."""
        if not self.exists():
            raise ConfigError(f"{self.root} is not a recon-grasp run (no {CONFIG_FILE})")
        try:
            return from_dict(tomllib.loads(self.config_file.read_text()))
        except tomllib.TOMLDecodeError as err:
            raise ConfigError(f"{self.config_file} is damaged: {err}") from None

    def check_same_config(self, cfg: PipelineConfig) -> None:
        """Refuse to continue a run with a config other than the one it was created with."""
        old = self.load_config()
        changed = changed_keys(old, cfg)
        if changed:
            raise ConfigChanged(
                f"run {self.root} was created with another config (changed: {', '.join(changed)}); "
                f"revert those keys, or start a new --run"
            )

    def freeze_config(self, cfg: PipelineConfig) -> None:
        """Write the resolved config once, when the run is created; its hash names it."""
        self.root.mkdir(parents=True, exist_ok=True)
        header = (
            f"# recon-grasp resolved pipeline, frozen at run creation. pipeline_hash = {config_hash(cfg)}\n"
        )
        write_bytes_atomic(self.config_file, (header + to_toml(cfg)).encode())

    def read_plan(self, stage: str) -> list[dict[str, Any]] | None:
        try:
            return json.loads(self.plan_path(stage).read_text())["shards"]
        except (FileNotFoundError, NotADirectoryError):  # no run yet, or a file on its path (`RunLock`)
            return None

    def write_plan(self, stage: str, cfg: PipelineConfig, shards: list[dict[str, Any]]) -> None:
        self.stage_dir(stage).mkdir(parents=True, exist_ok=True)
        self.logs_dir.mkdir(exist_ok=True)
        write_json_atomic(
            self.plan_path(stage), {"stage": stage, "pipeline_hash": config_hash(cfg), "shards": shards}
        )
