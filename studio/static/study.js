// The participant's view: the study's current step from /api/me – design (the design view,
// blinded: the block's letter, never its acquisition), rate (one 1–7 radio group per statement,
// the statement as its legend) or done.

import { request } from "./api.js";
import { DesignView } from "./design.js";
import { el } from "./dom.js";
import { clearMessage, showError } from "./message.js";

const SCALE_WORDS = { 1: "strongly disagree", 4: "neutral", 7: "strongly agree" };

export class ParticipantView {
  constructor(root) {
    this.root = root;
    this.study = null;
    this.view = null;
  }

  async open() {
    const me = await request("GET", "/api/me");
    this.study = me.study;
    // Opening one's link starts the study (its first step's clock starts now).
    await this._step(me.step || (await request("POST", "/api/me/start", {})));
  }

  /** Stop the shown step's view (the page is being replaced). */
  close() {
    if (this.view) this.view.close();
    this.view = null;
  }

  async _step(step) {
    this.close();
    clearMessage();
    // body[data-view="participant"] throughout; data-step says which step is shown.
    document.body.dataset.step = step.kind;
    if (step.kind === "done") {
      this.root.replaceChildren(
        el("h1", { text: this.study.name }),
        el("p", { id: "done", text: "Done: thank you! Every answer is saved; you may close this page." }),
      );
      return;
    }
    const rounds = this.study.rounds;
    const title = `Block ${step.block_label} of ${this.study.blocks}, round ${step.round} of ${rounds}`;
    const designBox = el("div", { class: "design-box" });
    const parts = [designBox];
    let ratingForm = null;
    if (step.kind === "rate") {
      ratingForm = this._ratingForm(step);
      parts.unshift(
        el("h1", { text: this.study.name }),
        el("p", {
          class: "instructions",
          text: "This is a new environment. Look at what your reward makes the robot do here (play it), then rate it.",
        }),
      );
    } else {
      const first = step.index === 0;
      parts.unshift(
        el("h1", { text: this.study.name }),
        el("p", {
          class: "instructions",
          text:
            (first
              ? `You will design a reward for a robot in ${this.study.blocks} block${this.study.blocks === 1 ? "" : "s"} ` +
                `of ${rounds} round${rounds === 1 ? "" : "s"}. `
              : "") + "Tune the weights until the robot does what you intend in this environment, then submit.",
        }),
      );
    }
    this.root.replaceChildren(...parts);
    this.view = new DesignView(designBox, step.design_id, {
      role: "participant",
      title,
      environmentId: step.environment_id,
      readOnly: step.kind === "rate",
      aside: ratingForm,
      submit: async (weights) => {
        const next = await request("POST", "/api/me/answers", { proxy: weights, expected_step: step.index });
        await this._step(next);
      },
    });
    await this.view.open();
  }

  _ratingForm(step) {
    const [low, high] = this.study.scale || [1, 7];
    const groups = this.study.statements.map((statement, i) => {
      const options = [];
      for (let value = low; value <= high; value++) {
        const id = `rating-${i}-${value}`;
        const words = SCALE_WORDS[value] ? ` (${SCALE_WORDS[value]})` : "";
        options.push(
          el(
            "span",
            { class: "rating-option" },
            el("input", { type: "radio", id, name: `rating-${i}`, value, required: true }),
            el("label", { for: id, text: `${value}${words}` }),
          ),
        );
      }
      return el("fieldset", { class: "rating" }, el("legend", { text: statement }), options);
    });
    const submit = el("button", { type: "submit", id: "submit-rating", text: "Submit ratings" });
    const form = el("form", { id: "rating-form", "aria-label": "your ratings" }, el("h2", { text: "Rate this behaviour" }), groups, submit);
    form.addEventListener("submit", async (event) => {
      event.preventDefault();
      const ratings = this.study.statements.map((_, i) => {
        const checked = form.querySelector(`input[name="rating-${i}"]:checked`);
        return checked ? Number(checked.value) : null;
      });
      if (ratings.includes(null)) {
        showError(new Error("Please answer every statement."));
        return;
      }
      submit.disabled = true;
      try {
        await this._step(await request("POST", "/api/me/ratings", { ratings, expected_step: step.index }));
      } catch (error) {
        submit.disabled = false;
        showError(error);
      }
    });
    return form;
  }
}
