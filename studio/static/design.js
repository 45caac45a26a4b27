// The design view: an environment of a design drawn from its scene, one control per feature,
// the plan of the weights redrawn after each release, a time scrubber with play/pause, submit ->
// answer -> the next proposal with its reason, the posterior over the rounds, the history, joint
// mode's environments and feature augmentation.

import { ApiError, dataUrl, request, stream } from "./api.js";
import { WeightControls } from "./controls.js";
import { el, formatNumber, svgEl, table } from "./dom.js";
import { renderHistory } from "./history.js";
import { clearMessage, showError, showNotice } from "./message.js";
import { PosteriorPanel } from "./posterior.js";
import { renderProposal } from "./proposal.js";
import { SceneView } from "./scene.js";

const ACQUISITIONS = [
  ["max_info", "most informative (max_info)"],
  ["random", "random"],
  ["difficult", "difficult"],
];
const DEFAULT_FRAME_MS = 200;

function weightsKey(designId) {
  return `ard-studio-weights:${designId}`;
}

/** The design view.
 * options: {role: "admin" | "participant", title?: string (participants: "Block A, round 1"),
 *   submit?: async (weights) => void (participants: the study's answer), readOnly?: bool (rating:
 *   the controls show the proxy but do not change), environmentId?: string (the step's),
 *   aside?: Element (shown beside the scene, under the controls: a participant's rating form)}. */
export class DesignView {
  constructor(root, designId, options = {}) {
    this.root = root;
    this.designId = designId;
    this.options = options;
    this.blinded = options.role === "participant";
    this.design = null;
    this.scenes = new Map(); // environment id -> {scene} | {png}
    this.shownId = null; // the environment on the main scene
    this.revisit = null; // {index, answer} while a history item is shown
    this.savedWeights = null; // the weights being edited, kept while revisiting
    this.planSequence = 0;
    this.timer = null;
    this.frameMs = DEFAULT_FRAME_MS;
    this.proposal = null;
    this.sceneReady = Promise.resolve();
  }

  /** Build the page and show the design; resolves when the first plan is drawn. */
  async open() {
    this._build();
    const design = await request("GET", `/api/designs/${encodeURIComponent(this.designId)}`);
    await this._show(design, { environmentId: this.options.environmentId || design.current_environment_id });
  }

  _build() {
    const readOnly = Boolean(this.options.readOnly);
    this.svg = svgEl("svg", { id: "scene", role: "img", "aria-label": "the environment" });
    this.sceneView = new SceneView(this.svg);
    this.time = el("input", { type: "range", id: "time", min: 0, max: 0, step: 1, value: 0 });
    this.timeValue = el("output", { for: "time", id: "time-value", text: "0" });
    this.play = el("button", { type: "button", id: "play", "aria-pressed": "false", text: "Play" });
    this.time.addEventListener("input", () => this._setTime(Number(this.time.value)));
    this.play.addEventListener("click", () => this._togglePlay());
    this.planSummary = el("div", { id: "plan-summary", "aria-live": "polite" });
    this.jointBox = el("div", { id: "joint-environments", hidden: true });
    this.revisitBar = el("div", { id: "revisit", hidden: true });
    this.heading = el("h1", { id: "design-title", text: "Design" });
    this.info = el("p", { id: "design-info", class: "quiet" });

    this.weightsBox = el("div", { id: "weights" });
    this.controls = new WeightControls(this.weightsBox, (requestedAt) => this._weightsChanged(requestedAt));
    this.addFeature = el("select", { id: "add-feature" });
    // An added feature gets its control at once: its weight goes with the answer that adds it.
    this.addFeature.addEventListener("change", () => this._pendingFeature());
    this.addFeatureRow = el(
      "div",
      { class: "field", hidden: true },
      el("label", { for: "add-feature", text: "Add a feature with the next answer" }),
      this.addFeature,
    );
    this.acquisition = el(
      "select",
      { id: "acquisition" },
      ACQUISITIONS.map(([value, text]) => el("option", { value, text })),
    );
    // Participants are blinded to the acquisition: no choice of it is on their page at all.
    this.acquisitionRow = this.blinded
      ? null
      : el(
          "div",
          { class: "field", hidden: readOnly },
          el("label", { for: "acquisition", text: "Propose the next environment by" }),
          this.acquisition,
        );
    this.submit = el("button", { type: "button", id: "submit", text: "Submit", hidden: readOnly });
    this.submit.addEventListener("click", () => this._submit());
    this.progress = el("progress", { id: "proposal-progress", max: 1, value: 0, hidden: true, "aria-label": "proposal progress" });
    this.proposalBox = el("section", { id: "proposal", "aria-live": "polite" });
    this.posteriorBox = el("section", { id: "posterior-panel" });
    this.posterior = new PosteriorPanel(this.posteriorBox);
    this.history = el("ol", { id: "history" });

    this.root.replaceChildren(
      el("header", { class: "design-header" }, this.heading, this.info),
      el(
        "div",
        { class: "design-grid" },
        el(
          "div",
          { class: "stage" },
          this.revisitBar,
          el("div", { class: "scene-box" }, this.svg),
          el(
            "div",
            { class: "time-row" },
            this.play,
            el("label", { for: "time", text: "Time step" }),
            this.time,
            this.timeValue,
          ),
          this.planSummary,
          this.jointBox,
        ),
        el(
          "div",
          { class: "side" },
          el("h2", { text: readOnly ? "Your proxy reward" : "Proxy reward (weights)" }),
          this.weightsBox,
          this.addFeatureRow,
          this.acquisitionRow,
          el("div", { class: "actions" }, this.submit, this.progress),
          this.options.aside || null,
          this.proposalBox,
        ),
      ),
      el(
        "div",
        { class: "lower-grid" },
        this.posteriorBox,
        el("section", { id: "history-panel" }, el("h2", { text: "History" }), this.history),
      ),
    );
  }

  /** Show a design (a Design answer) at one of its environments. */
  async _show(design, { environmentId, weights } = {}) {
    const featuresChanged = !this.design || this.design.features.join("\n") !== design.features.join("\n");
    this.design = design;
    this.shownId = environmentId || design.current_environment_id;
    this.proposal = design.proposal || this.proposal;
    if (this.proposal && !design.environments.some((e) => e.id === this.proposal.environment_id)) this.proposal = null;
    const where = this.options.title ? `${this.options.title} · ` : "";
    this.heading.textContent = this.blinded ? `${where}${design.world}` : `Design ${design.id}`;
    this.info.textContent = `${design.world} · ${design.mode} · version ${design.version} · ${design.environments.length} environment${design.environments.length === 1 ? "" : "s"}`;
    if (featuresChanged || weights) {
      this.controls.build(design.features, design.prior_low, design.prior_high, weights || this._startWeights());
    }
    this.controls.disabled = Boolean(this.options.readOnly);
    this._buildAddFeature();
    this._pendingFeature();
    this.proposalBox.hidden = Boolean(this.options.readOnly) && !this.proposal;
    renderProposal(this.proposalBox, this.proposal, this.blinded);
    renderHistory(this.history, design.answers, this.revisit ? this.revisit.index : null, (answer, i) =>
      this._revisit(answer, i),
    );
    // The trajectory first, then the chart (uPlot's drawing would hold up the trajectory's).
    await this._drawEnvironments(performance.now());
    await this.posterior.show(design.rounds, design.features, [design.prior_low, design.prior_high]);
  }

  /** The weights to start from: those being edited before a reload, else the last answer's proxy,
   * else the prior box's centre. */
  _startWeights() {
    const stored = sessionStorage.getItem(weightsKey(this.designId));
    if (stored && !this.options.readOnly) {
      try {
        const weights = JSON.parse(stored);
        if (this.design.features.every((f) => weights[f] > 0)) return weights;
      } catch {
        // not ours: ignore
      }
    }
    const answers = this.design.answers;
    return answers.length ? answers[answers.length - 1].proxy : {};
  }

  _buildAddFeature() {
    const extra = (this.design.extra_features || []).filter((f) => !this.design.features.includes(f));
    const keep = this.addFeature.value;
    this.addFeature.replaceChildren(
      el("option", { value: "", text: "none" }),
      ...extra.map((feature) => el("option", { value: feature, text: feature })),
    );
    if (extra.includes(keep)) this.addFeature.value = keep;
    this.addFeatureRow.hidden = this.blinded || Boolean(this.options.readOnly) || !extra.length;
  }

  /** Show a control for the feature chosen to add (or take it away when none is). */
  _pendingFeature() {
    const adding = this.addFeature.value;
    const features = adding ? [...this.design.features, adding] : this.design.features;
    const shown = [...this.controls.rows.keys()];
    if (shown.join("\n") === features.join("\n")) return;
    const weights = this.controls.weights;
    this.controls.build(features, this.design.prior_low, this.design.prior_high, weights);
    this.controls.disabled = Boolean(this.options.readOnly);
    if (adding) {
      const row = this.controls.rows.get(adding).slider.closest(".weight");
      row.classList.add("pending");
      row.append(el("span", { class: "pending-note", text: `${adding} joins with your next answer` }));
    }
  }

  /** The weights planned: the design's active features only (an added one counts from the answer on). */
  _planWeights() {
    const all = this.controls.weights;
    return Object.fromEntries(this.design.features.map((f) => [f, all[f]]));
  }

  /** The environments drawn: the shown one, and in joint mode every environment so far. */
  _drawnIds() {
    if (this.design.mode !== "joint") return [this.shownId];
    const ids = this.design.environments.map((e) => e.id);
    return [this.shownId, ...ids.filter((id) => id !== this.shownId)].slice(0, 64);
  }

  async _scene(environmentId) {
    if (!this.scenes.has(environmentId)) {
      const path = `/api/designs/${encodeURIComponent(this.designId)}/scene?environment_id=${encodeURIComponent(environmentId)}`;
      this.scenes.set(environmentId, await request("GET", path));
    }
    return this.scenes.get(environmentId);
  }

  /** Draw the scenes of the drawn environments, then plan the weights on them. */
  async _drawEnvironments(requestedAt) {
    const ids = this._drawnIds();
    // The plan is asked for at once, beside the scenes; every plan draws after the scenes are drawn.
    this.sceneReady = Promise.all(ids.map((id) => this._scene(id))).then((scenes) => this._drawScenes(ids, scenes));
    await this._plan(requestedAt);
  }

  _drawScenes(ids, scenes) {
    const main = scenes[0];
    if (main.scene) {
      this.sceneView.setScene(main.scene);
      this.frameMs = main.scene.time_step > 0 ? 1000 * main.scene.time_step : DEFAULT_FRAME_MS;
    } else {
      this.sceneView.setImage(main.png);
    }
    const label = main.scene ? `${main.scene.shapes.length} shapes` : "a picture";
    this.svg.setAttribute("aria-label", `environment ${this.shownId} of ${this.design.world} (${label})`);
    this.thumbs = new Map();
    if (this.design.mode === "joint") {
      const figures = ids.slice(1).map((id, i) => {
        const svg = svgEl("svg", { class: "thumb", role: "img", "aria-label": `environment ${id}` });
        const view = new SceneView(svg);
        if (scenes[i + 1].scene) view.setScene(scenes[i + 1].scene);
        else view.setImage(scenes[i + 1].png);
        const caption = el("figcaption", { text: id });
        this.thumbs.set(id, { view, caption });
        const button = el(
          "button",
          { type: "button", class: "thumb-button", "aria-label": `show environment ${id}`, onclick: () => this._showEnvironment(id) },
          svg,
        );
        return el("figure", { "data-environment-id": id }, button, caption);
      });
      this.jointBox.replaceChildren(
        el("h2", { text: "Every environment so far, with these weights (joint mode)" }),
        el("div", { class: "thumbs" }, figures),
      );
      this.jointBox.hidden = false;
    } else {
      this.jointBox.hidden = true;
    }
    this._drawFan();
  }

  async _showEnvironment(environmentId) {
    this.shownId = environmentId;
    await this._drawEnvironments(performance.now());
  }

  _drawFan() {
    const proposal = this.proposal;
    this.sceneView.setFan(proposal && proposal.environment_id === this.shownId ? proposal.samples : []);
  }

  _weightsChanged(requestedAt) {
    if (!this.revisit && !this.options.readOnly) {
      sessionStorage.setItem(weightsKey(this.designId), JSON.stringify(this.controls.weights));
    }
    this._plan(requestedAt).catch(showError);
  }

  /** Plan the controls' weights on the drawn environments and redraw their trajectories; an
   * answer that comes back after a newer request is dropped. */
  async _plan(requestedAt) {
    const sequence = ++this.planSequence;
    const ids = this._drawnIds();
    const weights = this._planWeights();
    const planned = request("POST", `/api/designs/${encodeURIComponent(this.designId)}/plan`, {
      environment_ids: ids,
      weights,
    });
    planned.catch(() => {}); // handled below, after the scenes
    let answer;
    try {
      await this.sceneReady;
      answer = await planned;
    } catch (error) {
      if (sequence === this.planSequence) showError(error);
      return;
    }
    if (sequence !== this.planSequence) return;
    const byId = new Map(answer.plans.map((plan) => [plan.environment_id, plan]));
    const shown = byId.get(this.shownId);
    const main = this.scenes.get(this.shownId);
    if (main && !main.scene) {
      // A world without a scene: the server's picture with this plan drawn in.
      const query = `environment_id=${encodeURIComponent(this.shownId)}&weights=${encodeURIComponent(JSON.stringify(weights))}`;
      try {
        const url = await dataUrl(`/api/designs/${encodeURIComponent(this.designId)}/png?${query}`);
        if (sequence !== this.planSequence) return;
        this.sceneView.setImage(url);
      } catch (error) {
        showError(error);
      }
    }
    const [path] = this.sceneView.setTrajectories([
      { positions: shown ? shown.positions : [], environmentId: this.shownId, id: "trajectory" },
    ]);
    path.dataset.requestedAt = String(requestedAt);
    path.dataset.drawnAt = String(performance.now());
    for (const [id, { view, caption }] of this.thumbs) {
      const plan = byId.get(id);
      view.setTrajectories([{ positions: plan ? plan.positions : [], environmentId: id }]);
      caption.textContent = plan ? `${id}: ${violationText(plan)}` : id;
    }
    const horizon = Math.max(0, (shown && shown.positions.length ? shown.positions.length : 1) - 1, this.sceneView.horizon);
    this.time.max = String(horizon);
    this.time.setAttribute("aria-valuetext", `step ${this.time.value} of ${horizon}`);
    this._setTime(Math.min(Number(this.time.value), horizon));
    this._summary(shown);
  }

  _summary(plan) {
    if (!plan) {
      this.planSummary.replaceChildren();
      return;
    }
    const violations = Object.entries(plan.violations);
    const features = Object.entries(plan.features);
    this.planSummary.replaceChildren(
      el(
        "p",
        { id: "violations", class: violations.some(([, n]) => n > 0) ? "bad" : "good" },
        `Violations on ${this.shownId}: ${violationText(plan)}`,
      ),
      table(
        "Feature sums of this plan",
        ["feature", "sum"],
        features.map(([feature, value]) => [feature, formatNumber(value)]),
        { id: "feature-sums" },
      ),
    );
  }

  _setTime(t) {
    this.time.value = String(t);
    this.timeValue.textContent = `${t} / ${this.time.max}`;
    this.time.setAttribute("aria-valuetext", `step ${t} of ${this.time.max}`);
    this.sceneView.setTime(t);
    for (const { view } of (this.thumbs || new Map()).values()) view.setTime(t);
  }

  _togglePlay() {
    if (this.timer) {
      this._stop();
      return;
    }
    if (Number(this.time.value) >= Number(this.time.max)) this._setTime(0);
    this.play.textContent = "Pause";
    this.play.setAttribute("aria-pressed", "true");
    this.timer = setInterval(() => {
      const next = Number(this.time.value) + 1;
      if (next > Number(this.time.max)) this._stop();
      else this._setTime(next);
    }, this.frameMs);
  }

  _stop() {
    clearInterval(this.timer);
    this.timer = null;
    this.play.textContent = "Play";
    this.play.setAttribute("aria-pressed", "false");
  }

  /** Show an answered environment with the proxy it was answered with. */
  async _revisit(answer, index) {
    if (!this.revisit) this.savedWeights = this.controls.weights;
    this.revisit = { answer, index };
    const environmentId = answer.environment_ids[answer.environment_ids.length - 1];
    this.controls.weights = answer.proxy;
    this.submit.disabled = true;
    const back = el("button", { type: "button", id: "back-to-current", text: "Back to the current environment" });
    back.addEventListener("click", () => this._leaveRevisit());
    this.revisitBar.replaceChildren(
      el("span", { text: `Round ${index + 1}: ${environmentId} with the proxy you answered. ` }),
      back,
    );
    this.revisitBar.hidden = false;
    renderHistory(this.history, this.design.answers, index, (a, i) => this._revisit(a, i));
    this.shownId = environmentId;
    await this._drawEnvironments(performance.now());
  }

  async _leaveRevisit() {
    this.revisit = null;
    this.revisitBar.hidden = true;
    this.submit.disabled = false;
    if (this.savedWeights) this.controls.weights = this.savedWeights;
    this.savedWeights = null;
    renderHistory(this.history, this.design.answers, null, (a, i) => this._revisit(a, i));
    this.shownId = this.options.environmentId || this.design.current_environment_id;
    await this._drawEnvironments(performance.now());
    this.submit.focus();
  }

  async _submit() {
    if (this.revisit || this.submit.disabled) return;
    this.submit.disabled = true;
    this._stop();
    clearMessage();
    const weights = this.controls.weights;
    try {
      if (this.options.submit) {
        this.progress.hidden = false;
        this.progress.removeAttribute("value");
        await this.options.submit(weights);
        return;
      }
      // The design's current environment (in joint mode the answer counts for all of them, whichever is shown).
      const environmentId = this.design.current_environment_id;
      const body = { environment_id: environmentId, proxy: weights, expected_version: this.design.version };
      if (this.addFeature.value) body.add_feature = this.addFeature.value;
      const id = encodeURIComponent(this.designId);
      let design;
      try {
        design = await request("POST", `/api/designs/${id}/answers`, body);
      } catch (error) {
        if (error instanceof ApiError && error.status === 409) {
          // Someone (another tab) answered first: show the design as it is now.
          await this._show(await request("GET", `/api/designs/${id}`), {});
          showNotice(`${error.message} The design was reloaded; submit again.`);
          return;
        }
        throw error;
      }
      sessionStorage.setItem(weightsKey(this.designId), JSON.stringify(weights));
      this.design = design;
      renderHistory(this.history, design.answers, null, (a, i) => this._revisit(a, i));
      this.posterior.show(design.rounds, design.features, [design.prior_low, design.prior_high]).catch(showError);
      this.proposal = await this._propose();
      const next = await request("GET", `/api/designs/${id}`);
      next.proposal = next.proposal || this.proposal;
      await this._show(next, {
        environmentId: this.proposal.environment_id,
        weights: body.add_feature ? weights : undefined,
      });
    } catch (error) {
      showError(error);
    } finally {
      this.progress.hidden = true;
      this.submit.disabled = Boolean(this.revisit);
    }
  }

  /** Ask for the next proposal and follow its progress; resolves to the Proposal. */
  async _propose() {
    let proposal = null;
    this.progress.hidden = false;
    this.progress.removeAttribute("value"); // indeterminate until the first progress event
    await stream(
      `/api/designs/${encodeURIComponent(this.designId)}/proposals`,
      { acquisition: this.acquisition.value },
      (event, data) => {
        if (event === "progress" && data.total > 0) {
          this.progress.max = data.total;
          this.progress.value = data.done;
        } else if (event === "proposal") {
          proposal = data;
        }
      },
    );
    if (!proposal) throw new ApiError(503, "the proposal stream ended without a proposal");
    return proposal;
  }

  /** Stop timers (the view is being replaced). */
  close() {
    if (this.timer) this._stop();
    if (this.posterior) this.posterior.close();
  }
}

function violationText(plan) {
  const entries = Object.entries(plan.violations);
  if (!entries.length) return "none counted";
  return entries.map(([name, count]) => `${name} ${formatNumber(count)}`).join(", ");
}
