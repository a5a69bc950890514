"""The GUI panel of one client (tabs Label, Scenes, View, Queue, Picks, Model, Report) and its hotkeys.

Every callback is one line calling a :class:`viewer.client_view.ClientView` method (the panel sees it
as a :class:`viewer.protocols.LabellingView`); the panel itself only
shows what the view's state and session hold (:meth:`Panel.update_panel`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from annotator.grasps import STRAY_MARGIN_M
from annotator.hotkeys import Hotkeys
from annotator.queue import ANY, LABEL_FILTERS, ORDERS
from annotator.session import SKIP_LABELLED_BY
from viewer import markup, navigation
from viewer.candidate_overlay import LABEL_NAMES
from viewer.keyboard import keyboard_html
from viewer.model_tab import ModelTab
from viewer.report_tab import ReportTab
from viewer.state import CLOUD_COLORS, COLOR_BY

if TYPE_CHECKING:
    from annotator.progress import Progress
    from viewer.protocols import LabellingView

SOURCES = (ANY, "human", "robot", "import", "synthetic")


def crop_caption(scorer: object) -> str:
    """What the crop shows: its size, what bright and black mean, the jaws and the dot."""
    crop = getattr(getattr(scorer, "model", None), "crop", None)
    if crop is None:
        return "*the CNN's view of the grasp; green: the jaws*"
    span = f"{crop.extent * 1000:.0f} mm" if crop.scale == "metric" else f"{crop.extent:.0f} px"
    return (
        f"*{span} across, grey stretched per crop: bright = nearest the camera (above the grasp centre), "
        f"black = farthest (down to {crop.depth_range_m * 1000:.0f} mm below it) or no depth · "
        "green: the jaws · red dot: predicted approach*"
    )


class Panel:
    """The controls of one client; each callback is one line calling a ClientView method."""

    def __init__(self, view: LabellingView) -> None:
        self.view = view
        gui, keys = view.client.gui, view.app.config.hotkeys
        self.gui = gui
        self._register_hotkeys(keys)
        gui.add_html(keyboard_html(keys))  # Enter / Escape give the keys back (viewer.keyboard)
        tabs = gui.add_tab_group()
        if view.app.config.picks_first:  # serve --picks: the first tab is the one shown
            self._add_picks_tab(tabs)
        with tabs.add_tab("Label"):
            with gui.add_form(None) as operator_form:  # Enter in the field submits it
                self.operator = gui.add_text(
                    "Operator", initial_value=view.state.operator, hint="your name; Enter or 'Use name' to label as it"
                )
                gui.add_button("Use name").on_click(lambda _e: view.set_operator(self.operator.value))
            operator_form.on_submit(lambda _e: view.set_operator(self.operator.value))
            self.operator.on_update(lambda _e: self.show_operator())
            self.operator_status = gui.add_markdown("")
            self.progress = gui.add_progress_bar(0.0)
            self.summary = gui.add_markdown("")
            buttons = gui.add_button_group(
                "Label", [f"{keys.feasible} feasible", f"{keys.infeasible} infeasible", f"{keys.skip} skip"]
            )
            buttons.on_click(lambda e: view.label(e.target.value.split()[1]))
            nav = gui.add_button_group("Move", [f"{keys.previous} prev", f"{keys.next} next", f"{keys.undo} undo"])
            nav.on_click(lambda e: self.navigate(e.target.value.split()[1]))
            self.finished = gui.add_markdown("", visible=False)
            self.next_scene = gui.add_button(f"Next scene with work ({keys.next})", visible=False)
            self.next_scene.on_click(lambda _e: view.open_next_scene())
            self.note = gui.add_text("Note", initial_value="", hint="saved with your next label, then cleared")
            with gui.add_folder("More", expand_by_default=False):
                gui.add_button("Next scene with work").on_click(lambda _e: view.open_next_scene())
                self.go_to = gui.add_text(
                    "Go to candidate", initial_value="", hint="16 hex digits, as report prints; or a pick: #12"
                )
                self.go_to.on_update(lambda e: view.go_to(e.target.value))
                gui.add_button(f"Keys ({keys.help})").on_click(lambda _e: view.show_help())
            self.candidate = gui.add_markdown("")
            self.hints = gui.add_markdown("")
            with gui.add_folder("CNN crop"):  # collapsible: the hints above stay in sight at 1024x600
                self.crop = gui.add_image(np.zeros((8, 8, 3), np.uint8), label=None)
                gui.add_markdown(crop_caption(view.app.scorer))
            with gui.add_folder("Last ten decisions"):
                self.recent = [gui.add_button_group("-", ["F", "X", "S", "go"], visible=False) for _ in range(10)]
                for row, handle in enumerate(self.recent):
                    handle.on_click(lambda e, row=row: self.edit_recent(row, e.target.value))
        with tabs.add_tab("Scenes"):
            self.scene = gui.add_dropdown("Scene", self.scene_options(), initial_value=self.scene_options()[0])
            self.scene.on_update(lambda e: self.choose_scene(e.target.value))
            self.scene_table = gui.add_markdown("")
            self.operators_table = gui.add_markdown("")
        if view.app.config.guide:
            with tabs.add_tab("Guide"):
                gui.add_markdown(markup.markdown_without_html(view.app.config.guide))
        with tabs.add_tab("View"):
            self.color_by = gui.add_dropdown("Colour grasps by", COLOR_BY, initial_value=view.state.color_by)
            self.color_by.on_update(lambda e: view.set_color_by(e.target.value))
            self.legend = gui.add_html("")
            self.cloud_color = gui.add_dropdown("Colour cloud by", CLOUD_COLORS, initial_value=view.state.cloud_color)
            self.cloud_color.on_update(lambda e: view.set_cloud_color(e.target.value))
            self.full_resolution = gui.add_checkbox("Full resolution cloud", initial_value=False)
            self.full_resolution.on_update(lambda e: view.set_full_resolution(e.target.value))
            self.show_stray = gui.add_checkbox(
                "Stray depth",
                initial_value=view.state.show_stray,
                hint=f"depth over {STRAY_MARGIN_M * 100:.0f} cm outside the working volume the guards estimated",
            )
            self.show_stray.on_update(lambda e: view.set_show_stray(e.target.value))
            self.stray_count = gui.add_markdown("")
            self.six_dof = gui.add_checkbox("6-DoF pose (off: 4-DoF)", initial_value=True)
            self.six_dof.on_update(lambda e: view.set_six_dof(e.target.value))
            self.show_gripper = gui.add_checkbox("Gripper (see-through)", initial_value=True)
            self.show_gripper.on_update(lambda e: view.set_show_gripper(e.target.value))
        with tabs.add_tab("Queue"):
            self.order = gui.add_dropdown("Order", ORDERS, initial_value=view.state.order)
            self.order.on_update(lambda e: view.set_order(e.target.value))
            self.skip_labelled_by = gui.add_dropdown(
                "Move past labels of",
                SKIP_LABELLED_BY,
                initial_value=view.state.skip_labelled_by,
                hint="anyone: operators split the work; me: every operator labels every grasp (agreement)",
            )
            self.skip_labelled_by.on_update(lambda e: view.set_skip_labelled_by(e.target.value))
            self.label_filter = gui.add_dropdown("Label", tuple(LABEL_FILTERS), initial_value=view.state.label_filter)
            self.label_filter.on_update(lambda e: view.set_filter(label=e.target.value))
            self.score_range = gui.add_multi_slider("Score", 0.0, 1.0, 0.01, (0.0, 1.0))
            self.score_range.on_update(lambda e: view.set_filter(score_range=e.target.value))
            self.source = gui.add_dropdown("Source", SOURCES, initial_value=ANY)
            self.source.on_update(lambda e: view.set_filter(source=e.target.value))
            self.operator_filter = gui.add_dropdown("Labelled by", (ANY,), initial_value=ANY)
            self.operator_filter.on_update(lambda e: view.set_filter(operator=e.target.value))
        if not view.app.config.picks_first:
            self._add_picks_tab(tabs)
        with tabs.add_tab("Model"):
            self.model_tab = ModelTab(view)
        with tabs.add_tab("Report") as report_tab:
            self.report_tab = ReportTab(view, report_tab)
        view.client.scene.on_click()(lambda e: view.select_by_ray(np.array(e.ray_origin), np.array(e.ray_direction)))

    def _add_picks_tab(self, tabs) -> None:
        from viewer.picks_view import PicksView

        with tabs.add_tab("Picks"):
            self.picks = PicksView(self.view, self.gui)

    def _register_hotkeys(self, keys: Hotkeys) -> None:
        actions = {
            "feasible": lambda: self.view.label("feasible"),
            "infeasible": lambda: self.view.label("infeasible"),
            "skip": lambda: self.view.label("skip"),
            "undo": self.view.undo,
            "next": self.view.next,
            "previous": self.view.previous,
            "help": self.view.show_help,
            "centre": self.view.centre,
        }
        self.commands = {}
        for action, key in keys.actions().items():
            handle = self.gui.add_command(action.capitalize(), hotkey=key, description=f"hotkey {key}")  # type: ignore[arg-type]
            handle.on_trigger(lambda _e, run=actions[action]: run())
            self.commands[action] = handle

    def help_markdown(self) -> str:
        keys = self.view.app.config.hotkeys
        what = {
            "feasible": "feasible, then the next candidate",
            "infeasible": "infeasible, then the next",
            "skip": "skip (seen, no opinion), then the next",
            "undo": "undo this tab's last label and go back to it",
            "next": "next candidate in the queue (on a finished scene: the next scene with work)",
            "previous": "previous candidate",
            "help": "this list",
            "centre": "turn the view to the selected candidate (it moves by itself only when the selection leaves the view)",
        }
        rows = ["| key | action |", "|---|---|"]
        rows += [f"| **{markup.text(key)}** | {what[action]} |" for action, key in keys.actions().items()]
        return "\n".join(rows)

    def navigate(self, what: str) -> None:
        {"prev": self.view.previous, "next": self.view.next, "undo": self.view.undo}[what]()

    def edit_recent(self, row: int, what: str) -> None:
        if what == "go":
            self.view.go_to_recent(row)
        else:
            self.view.relabel(row, {"F": "feasible", "X": "infeasible", "S": "skip"}[what])

    def choose_scene(self, option: str) -> None:
        index = self.scene_options().index(option) if option in self.scene_options() else None
        if index is not None and index != self.view.state.scene_index:
            self.view.open_scene(index)

    def scene_options(self) -> list[str]:
        return [f"{i + 1}. {name}" for i, name in enumerate(self.view.app.catalog.names())]

    def sync_filters(self) -> None:
        s = self.view.state
        self.label_filter.value = s.label_filter
        self.score_range.value = s.score_range
        self.source.value = s.source_filter
        self.operator_filter.value = s.operator_filter

    def show_stray_count(self, hidden: int, stray: int) -> None:
        """Under the Stray depth toggle: how many points of stray depth are hidden (or shown)."""
        if stray == 0:
            text = "*no stray depth in this scene*"
        elif hidden:
            text = f"*{hidden:,} points of stray depth hidden*"
        else:
            text = f"*{stray:,} points of stray depth shown*"
        self.stray_count.content = text

    def show_finished(self, p: Progress) -> None:
        """On a finished scene: that it is, and the next scene with work (its button, key N)."""
        view = self.view
        finished = view.grasps is not None and view.session.scene_finished
        following = navigation.next_scene_with_work(view.app.catalog, p, view.state.scene_index) if finished else None
        if finished:
            keys = view.app.config.hotkeys
            after = (
                f"**{markup.text(keys.next)}** or the button: the next scene with work, "
                f"{following + 1}. {markup.text(view.app.catalog.entries[following].name)}"
                if following is not None
                else "every scene's candidates are labelled"
            )
            text = f"✔ **Scene finished**: nothing left to label in this scene's queue.  \n{after}"
            if self.finished.content != text:
                self.finished.content = text
        if self.finished.visible != finished:
            self.finished.visible = finished
        if self.next_scene.visible != (following is not None):
            self.next_scene.visible = following is not None

    def show_operator(self) -> None:
        """Under the Operator field: the name labels are written under, and a typed name not in use yet."""
        committed = self.view.session.operator
        typed = self.operator.value.strip()
        line = f"labelling as **{markup.text(committed)}**" if committed else "⚠ **no operator: labels are refused**"
        if typed != committed:
            line += f"  \n*typed {markup.text(typed) if typed else 'nothing'}: Enter or* Use name *to label as it*"
        if self.operator_status.content != line:
            self.operator_status.content = line

    def show_crop(self, image: np.ndarray) -> None:
        self.crop.image = image

    def update_panel(self) -> None:
        """Progress, the selected candidate, its physics hints and the recent decisions."""
        view, s = self.view, self.view.state
        p = view.app.progress(view.session)
        self.progress.value = min(100.0, 100.0 * p.total_labelled / max(p.target, 1))
        prompt = "" if view.session.operator else "⚠ **Enter your name in *Operator* to label.**  \n"
        self.show_operator()
        self.summary.content = prompt + markup.headline(p, view.session.operator, s.scene_index)
        self.scene_table.content = markup.scenes_table(p, s.scene_index)
        self.operators_table.content = markup.operators_table(p)
        ops = (ANY, *view.app.book.operators())
        if tuple(self.operator_filter.options) != ops:
            self.operator_filter.options = ops
        self.show_finished(p)
        g, index = view.grasps, s.selected
        if g is None or index is None:
            self.candidate.content = "*no candidate selected*"
            self.hints.content = ""
        else:
            c = g.candidates
            code = int(view.session.labels.codes[index])
            label = LABEL_NAMES[code]
            who = view.session.labels.operators[index]
            pos = f"{view.session.position + 1}/{len(view.session.queue)}"
            kind = "CNN score" if g.score_kind == "cnn" else "sampler quality"
            self.candidate.content = (
                f"**candidate** `{int(c.ids[index]) & 0xFFFFFFFFFFFFFFFF:016x}` · queue {pos}  \n"
                f"{kind} **{g.scores[index]:.2f}** · width {c.width_m[index] * 1000:.1f} mm · "
                f"label **{label}**{f' ({markup.text(who)})' if who else ''}"
            )
            hints = g.hints(index, view.app.scorer, s.six_dof)
            self.hints.content = "**physics** " + ("6-DoF" if s.six_dof else "4-DoF") + "  \n" + hints.as_markdown()
        recent = list(view.session.recent)
        for row, handle in enumerate(self.recent):
            if row < len(recent):
                d = recent[row]
                flag = " ⚠" if d.flag else ""
                handle.label = f"{d.label} {d.candidate_id & 0xFFFFFFFFFFFFFFFF:016x}"[: len(d.label) + 9] + flag
                handle.visible = True
            else:
                handle.visible = False
