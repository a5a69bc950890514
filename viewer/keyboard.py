"""The page's keyboard rule: hotkeys never type into a field and never act while one takes text.

viser 1.1.1 delivers a hotkey (``gui.add_command(label, hotkey=...)``) through Mantine's
``useHotkeys`` on the page: a key pressed while an ``INPUT``, ``TEXTAREA`` or ``SELECT`` has focus
is not a hotkey, the field gets it. So a name typed in *Operator* and then F gives "anaf", and F
in a dropdown (a searchable Mantine ``Select``, an ``INPUT``) types an "f" into its search. The
page has no way to give the focus back, and the server hears neither the key nor the focus.

The rule (``docs/guide/labelling.md``, *Keys and fields*), applied on the page by
:data:`SCRIPT`:

- **Enter or Escape in any field gives the keys back**: the field loses focus (after the field has
  had the key: Enter still submits a form such as *Operator*'s, :data:`SETTLE_MS` later, and picks
  a dropdown's highlighted option; Escape still closes a dropdown's list);
- **a field that takes text types, never acts**: a text or number box, or a dropdown while its
  list is open (typing searches it);
- **every other control acts, never types**: a hotkey pressed on a closed dropdown, a checkbox,
  a slider or a button does what it does elsewhere and puts nothing into the control (the
  control loses focus first).

viser offers no hook for page code, so the script rides in an HTML element
(:func:`keyboard_html`): an image that cannot load runs it from its ``onerror`` attribute (React
sets the element's ``innerHTML``, which runs event attributes but no ``<script>``). It installs
itself once per page. It also names every labelled input for assistive technology: viser's label
points at an id that Mantine's text box does not carry, so the box gets the label's text as
``aria-label`` (the *Operator* field is then found by its label).
"""

from __future__ import annotations

import base64
import json

from annotator.hotkeys import Hotkeys

#: the page script; ``__KEYS__`` becomes the JSON list of hotkeys (lower case, as ``KeyboardEvent.key``)
SCRIPT = """
(() => {
  if (window.__binpickKeyboard) return;
  window.__binpickKeyboard = true;
  const KEYS = new Set(__KEYS__);
  const TEXT_TYPES = new Set(["", "text", "search", "number", "email", "password", "url", "tel"]);
  const isField = (el) =>
    !!el && (el.isContentEditable || ["INPUT", "TEXTAREA", "SELECT"].includes(el.tagName));
  const isDropdown = (el) => el.tagName === "INPUT" && el.getAttribute("aria-haspopup") === "listbox";
  const takesText = (el) => {
    if (el.isContentEditable || el.tagName === "TEXTAREA") return true;
    if (el.tagName !== "INPUT" || !TEXT_TYPES.has((el.getAttribute("type") || "").toLowerCase())) return false;
    return isDropdown(el) ? el.getAttribute("aria-expanded") === "true" : true;
  };
  document.addEventListener("keydown", (event) => {
    const el = event.target;
    if (!isField(el) || event.isComposing) return;
    if (event.key === "Enter" && el.form && el.tagName === "INPUT" && !isDropdown(el)) {
      event.preventDefault();  // submitted once viser has sent the field's last keystrokes
      const form = el.form;
      setTimeout(() => { form.requestSubmit(); el.blur(); }, __SETTLE_MS__);
      return;
    }
    if (event.key === "Enter" || event.key === "Escape") {
      setTimeout(() => el.blur(), 0);  // after the field's own use of the key
      return;
    }
    if (takesText(el) || event.ctrlKey || event.metaKey || event.altKey) return;
    if (!KEYS.has(event.key.toLowerCase())) return;
    event.preventDefault();
    event.stopPropagation();
    el.blur();
    const again = new KeyboardEvent("keydown", {key: event.key, code: event.code, shiftKey: event.shiftKey, bubbles: true});
    document.body.dispatchEvent(again);
  }, true);
  const nameInputs = () => {
    for (const label of document.querySelectorAll("label[for]")) {
      const row = label.closest(".mantine-Flex-root");
      const input = row && row.querySelector("input, textarea");
      const name = label.textContent.trim();
      if (input && name && !input.labels?.length && input.getAttribute("aria-label") !== name) {
        input.setAttribute("aria-label", name);
      }
    }
  };
  let due = false;
  new MutationObserver(() => {
    if (due) return;
    due = true;
    requestAnimationFrame(() => { due = false; nameInputs(); });
  }).observe(document.body, {childList: true, subtree: true});
  nameInputs();
})();
"""

#: Enter in a form's text field submits it this long after the key, milliseconds: viser sends a
#: field's keystrokes at most every 50 ms and keeps only the newest message waiting, so a submit sent
#: at once could take the place of the field's last keystrokes (the name would lose its last letter)
SETTLE_MS = 150
#: an image that never loads (an empty GIF is not an image), so its onerror runs
_BROKEN_IMAGE = "data:image/gif;base64,AA=="


def page_keys(hotkeys: Hotkeys) -> list[str]:
    """The hotkeys as the page's ``KeyboardEvent.key`` names, lower case (``"F"`` -> ``"f"``)."""
    return sorted({" " if key == "space" else key.lower() for key in hotkeys.actions().values()})


def keyboard_script(hotkeys: Hotkeys) -> str:
    """:data:`SCRIPT` for ``hotkeys``."""
    return SCRIPT.replace("__KEYS__", json.dumps(page_keys(hotkeys))).replace("__SETTLE_MS__", str(SETTLE_MS))


def keyboard_html(hotkeys: Hotkeys) -> str:
    """An invisible HTML element that installs :func:`keyboard_script` on the page it is shown in."""
    code = base64.b64encode(keyboard_script(hotkeys).encode()).decode("ascii")
    return (
        f'<img alt="" src="{_BROKEN_IMAGE}" style="display:none" '
        f"onerror=\"this.onerror=null;new Function(atob('{code}'))()\">"
    )
