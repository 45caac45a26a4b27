// One control per feature: a range slider over the log weight within the prior box and a number
// field with the weight itself (w = exp(log w); weights are positive, so the slider is log-scaled).
// A release of the slider (its `change` event, also each arrow key press) or an edit of the number
// field calls onChange(performance.now() at that moment).

import { el, formatNumber } from "./dom.js";

const STEPS = 300; // slider positions over the prior box

function safeId(text) {
  return String(text).replace(/[^A-Za-z0-9_-]/g, "_");
}

export class WeightControls {
  /** container: an element (emptied); onChange(requestedAt) after each release or edit. */
  constructor(container, onChange) {
    this.container = container;
    this.onChange = onChange;
    this.rows = new Map(); // feature -> {slider, number}
    // The exact log weights: a slider's value snaps to its steps, a typed weight need not.
    this.logWeights = new Map();
    this.low = -1;
    this.high = 1;
  }

  /** Build one row per feature in [low, high] (log weights), set to `weights` (feature -> w). */
  build(features, low, high, weights) {
    this.low = low;
    this.high = high;
    this.rows.clear();
    this.logWeights.clear();
    const step = (high - low) / STEPS;
    const rows = features.map((feature, index) => {
      // The index keeps ids distinct when two names differ only in characters an id cannot hold.
      const id = `weight-${index}-${safeId(feature)}`;
      const slider = el("input", {
        type: "range",
        id,
        min: low,
        max: high,
        step,
        "data-feature": feature,
        "aria-label": `weight of ${feature}`,
      });
      const number = el("input", {
        type: "number",
        id: `${id}-number`,
        min: formatNumber(Math.exp(low), 6),
        max: formatNumber(Math.exp(high), 6),
        step: "any",
        "data-feature-number": feature,
        "aria-label": `weight of ${feature} (number)`,
      });
      slider.addEventListener("input", () => this._set(feature, Number(slider.value)));
      slider.addEventListener("change", () => {
        const requestedAt = performance.now();
        this._set(feature, Number(slider.value));
        this.onChange(requestedAt);
      });
      number.addEventListener("change", () => {
        const requestedAt = performance.now();
        const weight = Number(number.value);
        if (!(weight > 0) || !Number.isFinite(weight)) {
          number.setAttribute("aria-invalid", "true");
          return;
        }
        number.removeAttribute("aria-invalid");
        // A weight outside the prior box is clamped to it, and the field then shows the clamped one.
        const log = Math.log(weight);
        this._set(feature, log, this.clamp(log) !== log);
        this.onChange(requestedAt);
      });
      this.rows.set(feature, { slider, number });
      return el(
        "div",
        { class: "weight" },
        el("label", { for: id, text: feature }),
        slider,
        number,
        el("output", { for: id, class: "log-weight", id: `${id}-log` }),
      );
    });
    this.container.replaceChildren(...rows);
    this.weights = weights;
  }

  /** Clamp a log weight into the prior box. */
  clamp(logWeight) {
    return Math.min(this.high, Math.max(this.low, logWeight));
  }

  _show(feature, logWeight, setNumber = true) {
    const { slider, number } = this.rows.get(feature);
    const weight = Math.exp(logWeight);
    slider.setAttribute("aria-valuetext", `${formatNumber(weight, 4)} (log ${formatNumber(logWeight, 3)})`);
    if (setNumber) number.value = formatNumber(weight, 4);
    const output = this.container.querySelector(`#${CSS.escape(slider.id)}-log`);
    if (output) output.textContent = `log ${formatNumber(logWeight, 3)}`;
  }

  _set(feature, logWeight, setNumber = true) {
    const value = this.clamp(logWeight);
    const { slider } = this.rows.get(feature);
    if (Number(slider.value) !== value) slider.value = String(value);
    this.logWeights.set(feature, value);
    this._show(feature, value, setNumber);
  }

  /** feature -> weight (positive). */
  get weights() {
    const result = {};
    for (const feature of this.rows.keys()) result[feature] = Math.exp(this.logWeights.get(feature));
    return result;
  }

  /** Set weights (feature -> w; a missing feature gets the box's centre or 1). */
  set weights(weights) {
    const centre = this.low <= 0 && this.high >= 0 ? 0 : (this.low + this.high) / 2;
    for (const feature of this.rows.keys()) {
      const weight = weights && weights[feature];
      this._set(feature, weight > 0 ? Math.log(weight) : centre);
    }
  }

  /** Turn every control on or off. */
  set disabled(value) {
    for (const { slider, number } of this.rows.values()) {
      slider.disabled = value;
      number.disabled = value;
    }
  }
}
