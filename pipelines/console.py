"""The one rich console (stderr, so stdout stays clean for --json) and the stage progress bar."""

from __future__ import annotations

from rich.console import Console
from rich.markup import escape
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from pipelines.engine.worker import ShardResult

console = Console(stderr=True)
"""Progress, notes and errors."""
out = Console()
"""Results a user may pipe: tables of status, inspect and keys."""


class RichProgress:
    """A progress bar per stage: shards done of total, samples, samples per second, elapsed and ETA."""

    def __init__(self) -> None:
        self._bar: Progress | None = None
        self._task: TaskID | None = None
        self._start_samples = 0

    def begin(self, stage: str, total: int, completed: int, samples: int) -> None:
        self._bar = Progress(
            TextColumn("[bold]{task.description:<8}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("shards · {task.fields[samples]} samples · {task.fields[rate]}/s"),
            TimeElapsedColumn(),
            TextColumn("ETA"),
            TimeRemainingColumn(),
            console=console,
            transient=False,
        )
        self._bar.start()
        self._task = self._bar.add_task(stage, total=total, completed=completed, samples=samples, rate="-")
        self._start_samples = samples

    def advance(self, result: ShardResult, completed: int, samples: int) -> None:
        self._show(samples, completed)

    def partial(self, samples: int) -> None:
        """Samples of the shards in the making too: a long shard (a held-out object's trials) moves the bar's
        count of samples before it is done."""
        self._show(samples)

    def _show(self, samples: int, completed: int | None = None) -> None:
        if self._bar is None or self._task is None:
            return
        elapsed = self._bar.tasks[0].elapsed or 0.0
        rate = f"{(samples - self._start_samples) / elapsed:.1f}" if elapsed > 0 else "-"
        extra = {} if completed is None else {"completed": completed}
        self._bar.update(self._task, samples=samples, rate=rate, **extra)

    def note(self, text: str) -> None:
        (self._bar.console if self._bar else console).print(f"[yellow]{escape(text)}", soft_wrap=True)

    def end(self) -> None:
        if self._bar is not None:
            self._bar.stop()
            self._bar = None


class TrainProgress:
    """A progress bar per model and epoch (steps done of the epoch, elapsed, ETA), and one line per epoch."""

    def __init__(self) -> None:
        self._bar: Progress | None = None
        self._task: TaskID | None = None

    def step(self, model: str, done: int, total: int) -> None:
        if self._bar is None:
            self._bar = Progress(
                TextColumn("[bold]{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("steps"),
                TimeElapsedColumn(),
                TextColumn("ETA"),
                TimeRemainingColumn(),
                console=console,
                transient=True,
            )
            self._bar.start()
        if self._task is None:
            self._task = self._bar.add_task(model, total=total)
        self._bar.update(self._task, completed=done, total=total, description=model)

    def epoch(self, model: str, m: dict[str, float]) -> None:
        score = f", val IoU {m['val_score']:.3f}" if "val_score" in m else ""  # train.select_by = "val_iou"
        score += f", val ROC-AUC {m['val_auc']:.3f}" if "val_auc" in m else ""  # a grasp net
        val = f"val {m['val_loss']:.4f}" if "val_loss" in m else "not validated (validate_from)"
        text = f"{model} epoch {m['epoch']}: train {m['train_loss']:.4f}, {val}{score} ({m['seconds']:.1f} s)"
        if self._bar is not None and self._task is not None:
            self._bar.remove_task(self._task)  # the next epoch starts its bar from zero
            self._task = None
        (self._bar.console if self._bar else console).print(escape(text), highlight=False)

    def end(self) -> None:
        if self._bar is not None:
            self._bar.stop()
            self._bar = None
