"""The Model tab of one client: the model in use, Retrain (epochs, labels, disagreement rule, from
the model in use or scratch) with a progress bar, loss and validation AP per epoch and Cancel,
then Switch to the new model / Switch back. Callbacks are one line calling :class:`ModelTab`
methods, which call :class:`viewer.model_control.ModelControl` (tests call the same methods)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from store.errors import BinpickError
from viewer.markup import text as md
from viewer.model_control import LABEL_SOURCES, START_FROM, RetrainRequest

if TYPE_CHECKING:
    from viewer.protocols import LabellingView


def _num(value: Any, digits: int = 3) -> str:
    return "n/a" if not isinstance(value, int | float) or value != value else f"{value:.{digits}f}"


def epochs_table(history: list[dict[str, Any]]) -> str:
    """Markdown: one row per epoch, training loss and validation AP / ROC-AUC."""
    if not history:
        return ""
    rows = ["| epoch | loss | val AP | val ROC-AUC |", "|---|---|---|---|"]
    for row in history:  # a loop over epochs
        rows.append(
            f"| {row.get('epoch')} | {_num(row.get('train_loss'), 4)} | {_num(row.get('average_precision'))} "
            f"| {_num(row.get('roc_auc'))} |"
        )
    return "\n".join(rows)


class ModelTab:
    """The controls of the Model tab for ``view``; built inside the tab's container."""

    def __init__(self, view: LabellingView) -> None:
        self.view = view
        self.control = view.app.models
        gui = view.client.gui
        self.in_use = gui.add_markdown("")
        with gui.add_folder("Retrain"):
            self.epochs = gui.add_number("Epochs", 10, min=1, max=500, step=1)
            self.labels = gui.add_dropdown(
                "Labels from", tuple(LABEL_SOURCES), initial_value=self.control.default_labels()
            )
            self.disagreements = gui.add_dropdown("Disagreements", ("exclude", "majority"), initial_value="exclude")
            self.start_from = gui.add_dropdown("Start from", START_FROM, initial_value=START_FROM[0])
            self.retrain_button = gui.add_button("Retrain")
            self.retrain_button.on_click(lambda _e: self.retrain())
            self.cancel_button = gui.add_button("Cancel retrain", disabled=True)
            self.cancel_button.on_click(lambda _e: self.cancel())
            self.progress = gui.add_progress_bar(0.0)
            self.job = gui.add_markdown("")
            self.epochs_md = gui.add_markdown("")
        self.switch_button = gui.add_button("Switch to the new model", visible=False)
        self.switch_button.on_click(lambda _e: self.switch())
        self.back_button = gui.add_button("Switch back", visible=False)
        self.back_button.on_click(lambda _e: self.switch_back())
        self.control.subscribe(self.refresh)
        self.refresh()

    def request(self) -> RetrainRequest:
        """The retrain the controls ask for (ConfigError naming a bad value)."""
        return RetrainRequest(
            epochs=int(self.epochs.value),
            labels=str(self.labels.value),
            disagreements="majority" if self.disagreements.value == "majority" else "exclude",
            start_from=str(self.start_from.value),
        )

    def retrain(self) -> bool:
        """Start a retrain with the controls' values; False (and a notification) when refused."""
        try:
            self.control.start_retrain(self.request())
        except BinpickError as error:
            self.view.notify("Cannot retrain", str(error), error=True)
            return False
        return True

    def cancel(self) -> None:
        self.control.cancel()

    def switch(self) -> None:
        folder = self.control.new_version_ready
        if folder is not None:
            self.control.switch_to(folder)

    def switch_back(self) -> None:
        self.control.switch_back()

    def refresh(self) -> None:
        """Show the control's state: the model in use, the job's progress and epochs, the switch offers."""
        c = self.control
        version = c.scorer.version
        folder = c.folder
        self.in_use.content = (
            f"**Model in use:** {md(version)} ({md(folder.name if folder else '')})"
            if version
            else "**Model in use:** none (the sampler's quality)"
        ) + (" · *switching, re-scoring the open scenes…*" if c.switching else "")
        job = c.job
        running = job is not None and not job.state.done
        self.retrain_button.disabled = running
        self.cancel_button.disabled = not running
        if job is not None:
            s = job.state
            self.progress.value = 100.0 * s.fraction
            line = {
                "starting": "starting the retrain process…",
                "running": f"{s.phase}: epoch {s.epoch} / {s.epochs}"
                + (f", {s.crops} labelled crops" if s.crops else ""),
                "finished": "finished",
                "failed": f"failed: {s.message}",
                "cancelled": s.message,
            }[s.status]
            if s.status == "finished" and s.result is not None:
                ap = s.result.get("metrics", {}).get("average_precision")
                line = (
                    f"finished: {s.result['version']} (parent {s.result.get('parent_version')}), held-out AP {_num(ap)}"
                )
            self.job.content = f"**Retrain:** {md(line)}"
            self.epochs_md.content = epochs_table(s.history)
        self.switch_button.visible = c.new_version_ready is not None and not c.switching
        self.back_button.visible = c.previous is not None and not c.switching
        if c.previous is not None:
            self.back_button.label = f"Switch back to {c.previous.version or 'the sampler'}"
