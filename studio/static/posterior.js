// The posterior panel: each feature's marginal of log w over the rounds (mean and interval) as a
// uPlot chart, the latest round as a table (for reading and for screen readers), and the
// diagnostics' warnings in plain words. uPlot is loaded when the first chart is drawn, so it
// never delays the first paint.

import { el, formatNumber, table } from "./dom.js";

const COLOURS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf"];
let uPlotModule = null;

function colour(i) {
  return COLOURS[i % COLOURS.length];
}

function translucent(hex, alpha) {
  const n = parseInt(hex.slice(1), 16);
  return `rgba(${(n >> 16) & 255}, ${(n >> 8) & 255}, ${n & 255}, ${alpha})`;
}

export class PosteriorPanel {
  /** container: the panel's element (emptied). */
  constructor(container) {
    this.chart = null;
    this.chartBox = el("div", { id: "posterior", role: "img", "aria-label": "posterior of the log weights per round" });
    this.legend = el("ul", { class: "legend", "aria-hidden": "true" });
    this.tableBox = el("div", { class: "posterior-table" });
    this.warnings = el("ul", { id: "warnings", "aria-live": "polite" });
    container.replaceChildren(
      el("h2", { text: "Posterior" }),
      this.chartBox,
      this.legend,
      this.tableBox,
      el("h3", { text: "Warnings" }),
      this.warnings,
    );
    this._resize = () => {
      if (this.chart) this.chart.setSize({ width: this._width(), height: 220 });
    };
    window.addEventListener("resize", this._resize);
  }

  /** Stop following the window's size (the view is being replaced). */
  close() {
    window.removeEventListener("resize", this._resize);
    if (this.chart) this.chart.destroy();
    this.chart = null;
  }

  _width() {
    return Math.max(240, this.chartBox.clientWidth || 420);
  }

  /** Show a design's rounds [{version, summary}] over its features. */
  async show(rounds, features, prior) {
    const latest = rounds.length ? rounds[rounds.length - 1].summary : null;
    const probability = latest ? Math.round(100 * latest.interval_probability) : 90;
    this._table(latest, probability, prior);
    this.warnings.replaceChildren(
      ...(latest && latest.warnings.length
        ? latest.warnings.map((text) => el("li", { text }))
        : [el("li", { class: "quiet", text: latest ? "None: the posterior looks well estimated." : "No answers yet." })]),
    );
    this.chartBox.setAttribute(
      "aria-label",
      `posterior of the log weights over ${rounds.length} round${rounds.length === 1 ? "" : "s"}: ` +
        "each feature's mean and " +
        `${probability} % interval`,
    );
    if (!rounds.length) {
      if (this.chart) this.chart.destroy();
      this.chart = null;
      this.legend.replaceChildren();
      this.chartBox.replaceChildren(el("p", { class: "quiet", text: "The chart starts with the first answer." }));
      return;
    }
    if (!uPlotModule) uPlotModule = (await import("./vendor/uPlot.esm.js")).default;
    this._chart(rounds, features, probability, prior);
  }

  _table(latest, probability, prior) {
    if (!latest) {
      this.tableBox.replaceChildren(
        el("p", {
          class: "quiet",
          text: `The prior: every log weight uniform in [${formatNumber(prior[0])}, ${formatNumber(prior[1])}].`,
        }),
      );
      return;
    }
    this.tableBox.replaceChildren(
      table(
        `After ${latest.num_observations} answer${latest.num_observations === 1 ? "" : "s"} (log weights)`,
        ["feature", "mean", `${probability} % interval`, "sd", "mean weight", "ESS"],
        latest.features.map((row) => [
          row.feature,
          formatNumber(row.mean),
          `[${formatNumber(row.interval_low)}, ${formatNumber(row.interval_high)}]`,
          formatNumber(row.sd),
          formatNumber(row.weight_mean),
          formatNumber(row.ess),
        ]),
      ),
    );
  }

  _chart(rounds, features, probability, prior) {
    const xs = rounds.map((_, i) => i + 1);
    const data = [xs];
    const series = [{ label: "round" }];
    const intervals = []; // per feature: [low per round, high per round]
    features.forEach((feature, i) => {
      const rows = rounds.map((round) => round.summary.features.find((row) => row.feature === feature) || null);
      data.push(rows.map((row) => (row ? row.mean : null)));
      intervals.push([rows.map((row) => (row ? row.interval_low : null)), rows.map((row) => (row ? row.interval_high : null))]);
      series.push({ label: `${feature} mean`, stroke: colour(i), width: 2, points: { show: true, size: 7, fill: colour(i) } });
    });
    // Each round's interval as a whisker per feature, side by side (a band needs two rounds).
    const whiskers = (u) => {
      const ctx = u.ctx;
      const ratio = window.devicePixelRatio || 1;
      ctx.save();
      ctx.lineWidth = 2 * ratio;
      features.forEach((_, i) => {
        const offset = (i - (features.length - 1) / 2) * 8 * ratio;
        ctx.strokeStyle = translucent(colour(i), 0.6);
        const [lows, highs] = intervals[i];
        xs.forEach((x, k) => {
          if (lows[k] === null) return;
          const left = u.valToPos(x, "x", true) + offset;
          const top = u.valToPos(highs[k], "y", true);
          const bottom = u.valToPos(lows[k], "y", true);
          ctx.beginPath();
          ctx.moveTo(left, top);
          ctx.lineTo(left, bottom);
          ctx.moveTo(left - 3 * ratio, top);
          ctx.lineTo(left + 3 * ratio, top);
          ctx.moveTo(left - 3 * ratio, bottom);
          ctx.lineTo(left + 3 * ratio, bottom);
          ctx.stroke();
        });
      });
      ctx.restore();
    };
    const options = {
      width: this._width(),
      height: 220,
      legend: { show: false },
      cursor: { drag: { x: false, y: false } },
      scales: { x: { time: false, range: () => [0.5, xs.length + 0.5] }, y: { range: () => prior } },
      axes: [
        { label: "round", incrs: [1], values: (_, ticks) => ticks.map((t) => (Number.isInteger(t) ? String(t) : "")) },
        { label: "log weight" },
      ],
      series,
      hooks: { draw: [whiskers] },
    };
    if (this.chart) this.chart.destroy();
    this.chartBox.replaceChildren();
    this.chart = new uPlotModule(options, data, this.chartBox);
    this.legend.replaceChildren(
      ...features.map((feature, i) => {
        const swatch = el("span", { class: "swatch" });
        swatch.style.background = colour(i); // CSSOM, not a style attribute (a strict CSP allows it)
        return el("li", {}, swatch, feature);
      }),
    );
  }
}
