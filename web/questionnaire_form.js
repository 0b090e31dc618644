// The participant page's questionnaire form: its answers, and the form driven by mouse,
// keyboard or gamepad (the focus moves item by item, the stick steps a slider or a Likert
// item). The page (ui.js) draws the form (screens.js) and hands its keys and pad frames here.

export class QuestionnaireForm {
  /**
   * @param {{doc: Document, input: object, advance: () => void, submit: (answers: object) => void}} deps
   *   advance: the panel's button (submit, when the focus is on it); submit: the answers, complete.
   */
  constructor({ doc, input, advance, submit }) {
    this.doc = doc;
    this.input = input;
    this.onAdvance = advance;
    this.onSubmit = submit;
    this.padStick = { at: 0, dir: null }; // the stick's steps (edge + repeat)
    this.$ = (id) => doc.getElementById(id);
  }

  /** The questionnaire's item boxes, in order. */
  items() {
    return [...this.$("panel-body").querySelectorAll(".q-item")];
  }

  /** The answers on the form: item id -> number, text or null (not answered). */
  answers() {
    const out = {};
    for (const box of this.items()) {
      const id = box.dataset.item;
      if (box.dataset.type === "slider") {
        const input = box.querySelector("input");
        out[id] = input.dataset.touched === "true" ? Number(input.value) : null;
      } else if (box.dataset.type === "likert") {
        const checked = box.querySelector("input:checked");
        out[id] = checked ? Number(checked.value) : null;
      } else {
        const text = box.querySelector("textarea").value;
        out[id] = text.trim() ? text : null;
      }
    }
    return out;
  }

  /** Submit the answers, or point at the first required item left unanswered. */
  submit() {
    const answers = this.answers();
    const missing = this.items().filter((b) => b.dataset.required === "true" && answers[b.dataset.item] === null);
    for (const b of this.items()) b.dataset.missing = String(missing.includes(b));
    if (missing.length) {
      this.$("panel-hint").textContent = `Please answer every question (${missing.length} left).`;
      this.focusItem(missing[0]);
      return;
    }
    this.onSubmit(answers);
  }

  focusItem(box) {
    const target = box.querySelector("input:checked") || box.querySelector("input, textarea");
    target.focus({ preventScroll: false });
    box.scrollIntoView({ block: "nearest" });
  }

  /** The item box holding the focus (-1: none, e.g. the submit button). */
  focusedIndex() {
    return this.items().findIndex((b) => b.contains(this.doc.activeElement));
  }

  /** Move the focus `by` items (past the last: the submit button). */
  moveFocus(by) {
    const items = this.items();
    const at = this.focusedIndex();
    const next = at < 0 ? (by > 0 ? items.length : items.length - 1) : at + by;
    if (next >= items.length) this.$("panel-action").focus();
    else this.focusItem(items[Math.max(0, next)]);
  }

  /** Change the focused item's answer by `steps` (slider: 5 points a step; Likert: one point). */
  nudge(steps) {
    const box = this.items()[this.focusedIndex()];
    if (!box) return;
    if (box.dataset.type === "slider") {
      const input = box.querySelector("input");
      input.value = String(Math.max(0, Math.min(100, Number(input.value) + 5 * steps)));
      this.touched(input);
      input.focus();
    } else if (box.dataset.type === "likert") {
      const radios = [...box.querySelectorAll("input")];
      const at = radios.findIndex((r) => r.checked);
      const next = radios[Math.max(0, Math.min(radios.length - 1, at < 0 ? Math.floor(radios.length / 2) : at + steps))];
      next.checked = true;
      next.focus();
    }
  }

  /** A slider the participant moved: it counts as answered and shows its value. */
  touched(input) {
    input.dataset.touched = "true";
    input.setAttribute("aria-valuetext", input.value);
    const out = input.closest(".q-item").querySelector(".q-value");
    if (out) out.textContent = input.value;
  }

  /** A key on the questionnaire screen: Enter goes to the next question (or submits on the
   * button); in a text box it is a new line. Arrows, Tab, Space work as in any form. */
  key(e) {
    if (e.key !== "Enter" || e.target?.tagName === "TEXTAREA") return;
    e.preventDefault();
    if (this.doc.activeElement === this.$("panel-action")) this.onAdvance();
    else this.moveFocus(1);
  }

  /** The gamepad on the questionnaire screen: the stick steps (once, then every 300 ms while held). */
  pad(now, polled) {
    // Arrow keys also move the stick: those are the form's own (a slider's, a radio group's).
    const fromPad = polled.source === "gamepad" && this.input.held.size === 0;
    const [x, y] = fromPad ? polled.stick : [0, 0];
    const dir = Math.abs(y) > 0.6 ? (y > 0 ? "up" : "down") : Math.abs(x) > 0.6 ? (x > 0 ? "right" : "left") : null;
    const st = this.padStick;
    if (dir !== st.dir || (dir && now - st.at > 300)) {
      st.dir = dir;
      st.at = now;
      if (dir === "up") this.moveFocus(-1);
      else if (dir === "down") this.moveFocus(1);
      else if (dir) this.nudge(dir === "right" ? 1 : -1);
    }
    if (polled.pressed) {
      if (this.doc.activeElement === this.$("panel-action")) this.onAdvance();
      else this.moveFocus(1);
    }
  }
}
