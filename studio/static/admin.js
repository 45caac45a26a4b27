// The admin view: the worlds, free designs (start one, open one), and studies (create one with its
// settings and statements; see each participant's link and progress).

import { request } from "./api.js";
import { el, table } from "./dom.js";
import { clearMessage, showError } from "./message.js";

const ACQUISITIONS = ["max_info", "random", "difficult"];
// The statements a new study starts with (editable; the server has the same defaults).
const STATEMENTS = [
  "The robot's behaviour in this environment is what I intended.",
  "I would be comfortable deploying this reward in environments like this one.",
];

/** A link of the server's that is safe to put in an href (http or https only). */
function safeLink(link) {
  try {
    const url = new URL(link, location.href);
    return url.protocol === "http:" || url.protocol === "https:" ? url.href : null;
  } catch {
    return null;
  }
}

// Optional inference sizes (empty: the service's defaults), as CreateDesign / a study's session take them.
const SIZES = [
  ["num_particles", "Particles"],
  ["num_normalisers", "Normalisers"],
  ["num_candidates", "Candidates per proposal"],
  ["num_proposal_particles", "Particles per proposal"],
  ["rejuvenation_steps", "Rejuvenation steps"],
  ["seed", "Seed"],
];

function sizeFields(prefix) {
  const inputs = SIZES.map(([name, text]) => [
    name,
    text,
    el("input", { type: "number", id: `${prefix}-${name.replace(/_/g, "-")}`, min: name === "seed" || name === "rejuvenation_steps" ? 0 : 1, step: 1, "data-size": name }),
  ]);
  const box = el(
    "fieldset",
    { class: "sizes" },
    el("legend", { text: "Inference sizes (empty: the service's defaults)" }),
    inputs.map(([, text, input]) => field(input.id, text, input)),
  );
  const values = () => {
    const result = {};
    for (const [name, , input] of inputs) if (input.value !== "") result[name] = Number(input.value);
    return result;
  };
  return [box, values];
}

function field(id, text, control) {
  return el("div", { class: "field" }, el("label", { for: id, text }), control);
}

export class AdminView {
  /** onOpenDesign(id): show a design. */
  constructor(root, onOpenDesign) {
    this.root = root;
    this.onOpenDesign = onOpenDesign;
    this.worlds = [];
  }

  async open() {
    this._build();
    const [worlds, designs, studies] = await Promise.all([
      request("GET", "/api/worlds"),
      request("GET", "/api/designs"),
      request("GET", "/api/studies").catch(() => ({ studies: [] })),
    ]);
    this.worlds = worlds.worlds;
    this._showWorlds();
    this._showDesigns(designs.designs);
    this._showStudies(studies.studies);
  }

  _build() {
    this.worldsBox = el("div", { id: "worlds" });
    this.world = el("select", { id: "design-world" });
    this.mode = el("select", { id: "design-mode" }, ["independent", "joint"].map((m) => el("option", { value: m, text: m })));
    this.planner = el("select", { id: "design-planner" });
    this.world.addEventListener("change", () => this._showPlanners());
    const create = el("button", { type: "submit", id: "create-design", text: "Start a design" });
    const [designSizes, designSizeValues] = sizeFields("design");
    this.designSizes = designSizeValues;
    const designForm = el(
      "form",
      { id: "new-design", "aria-labelledby": "new-design-title" },
      el("h2", { id: "new-design-title", text: "New design" }),
      field("design-world", "World", this.world),
      field("design-mode", "Mode", this.mode),
      field("design-planner", "Planner", this.planner),
      designSizes,
      create,
    );
    designForm.addEventListener("submit", (event) => {
      event.preventDefault();
      this._createDesign().catch(showError);
    });
    this.designsBox = el("div", { id: "designs" });

    this.studyName = el("input", { id: "study-name", type: "text", required: true, maxlength: 200, value: "study" });
    this.studyWorld = el("select", { id: "study-world" });
    this.studyPlanner = el("select", { id: "study-planner" });
    this.studyWorld.addEventListener("change", () => {
      this._showAcquisitions();
      this._showPlanners();
    });
    this.acquisitionBoxes = ACQUISITIONS.map((name) =>
      el("input", { type: "checkbox", id: `study-acquisition-${name}`, name: "acquisition", value: name, checked: true }),
    );
    this.rounds = el("input", { id: "study-rounds", type: "number", min: 1, max: 20, step: 1, value: 3, required: true });
    this.participants = el("input", {
      id: "study-participants",
      type: "number",
      min: 1,
      max: 500,
      step: 1,
      value: 3,
      required: true,
    });
    this.studyMode = el("select", { id: "study-mode" }, ["independent", "joint"].map((m) => el("option", { value: m, text: m })));
    this.statements = el("textarea", { id: "study-statements", rows: 4, cols: 60 });
    this.statements.value = STATEMENTS.join("\n");
    const [studySizes, studySizeValues] = sizeFields("study");
    this.studySizes = studySizeValues;
    const studyForm = el(
      "form",
      { id: "new-study", "aria-labelledby": "new-study-title" },
      el("h2", { id: "new-study-title", text: "New study" }),
      field("study-name", "Name", this.studyName),
      field("study-world", "World", this.studyWorld),
      el(
        "fieldset",
        { id: "study-acquisitions" },
        el("legend", { text: "Acquisitions compared (one block each, blinded to participants)" }),
        this.acquisitionBoxes.map((box) => el("span", { class: "check" }, box, el("label", { for: box.id, text: box.value }))),
      ),
      field("study-planner", "Planner", this.studyPlanner),
      field("study-rounds", "Rounds per block", this.rounds),
      field("study-participants", "Participants", this.participants),
      field("study-mode", "Mode", this.studyMode),
      field("study-statements", "Statements to rate, one per line (1 = strongly disagree, 7 = strongly agree)", this.statements),
      studySizes,
      el("button", { type: "submit", id: "create-study", text: "Create the study" }),
    );
    studyForm.addEventListener("submit", (event) => {
      event.preventDefault();
      this._createStudy().catch(showError);
    });
    this.studiesBox = el("div", { id: "studies" });

    this.root.replaceChildren(
      el("h1", { text: "Studio" }),
      el("section", { id: "worlds-panel" }, el("h2", { text: "Worlds" }), this.worldsBox),
      el("div", { class: "admin-grid" }, designForm, el("section", { id: "designs-panel" }, el("h2", { text: "Designs" }), this.designsBox)),
      el("div", { class: "admin-grid" }, studyForm, el("section", { id: "studies-panel" }, el("h2", { text: "Studies" }), this.studiesBox)),
    );
  }

  _showWorlds() {
    this.worldsBox.replaceChildren(
      table(
        "",
        ["world", "features", "extra features", "scene", "planners", "horizon"],
        this.worlds.map((w) => [
          w.name,
          w.features.join(", "),
          w.extra_features.join(", ") || "–",
          w.has_scene ? "drawn" : w.can_render ? "picture" : "none",
          w.planners.join(", ") || "default",
          String(w.horizon),
        ]),
        { id: "worlds-table" },
      ),
    );
    for (const select of [this.world, this.studyWorld]) {
      select.replaceChildren(...this.worlds.map((w) => el("option", { value: w.name, text: w.name })));
    }
    this._showPlanners();
    this._showAcquisitions();
  }

  _worldInfo(name) {
    return this.worlds.find((w) => w.name === name);
  }

  _showPlanners() {
    for (const [select, worldSelect] of [
      [this.planner, this.world],
      [this.studyPlanner, this.studyWorld],
    ]) {
      const world = this._worldInfo(worldSelect.value);
      const planners = world && world.planners.length ? world.planners : [""];
      // The first preset is the world's default: sent as "" (the service's default).
      select.replaceChildren(
        ...planners.map((p, i) => el("option", { value: i === 0 ? "" : p, text: i === 0 ? `${p || "default"} (default)` : p })),
      );
    }
  }

  _showAcquisitions() {
    const world = this._worldInfo(this.studyWorld.value);
    for (const box of this.acquisitionBoxes) {
      if (box.value !== "difficult") continue;
      box.disabled = Boolean(world && !world.has_difficulty);
      if (box.disabled) box.checked = false;
    }
  }

  _showDesigns(designs) {
    if (!designs.length) {
      this.designsBox.replaceChildren(el("p", { class: "quiet", text: "No designs yet." }));
      return;
    }
    this.designsBox.replaceChildren(
      el(
        "ul",
        { class: "design-list" },
        designs.map((d) =>
          el(
            "li",
            {},
            el("button", {
              type: "button",
              class: "open-design",
              "data-design-id": d.id,
              text: `${d.world} · ${d.mode} · ${d.num_environments} environment${d.num_environments === 1 ? "" : "s"} · version ${d.version} (${d.id})`,
              onclick: () => this.onOpenDesign(d.id),
            }),
          ),
        ),
      ),
    );
  }

  async _createDesign() {
    clearMessage();
    const body = { world: this.world.value, mode: this.mode.value, ...this.designSizes() };
    if (this.planner.value) body.planner = this.planner.value;
    const design = await request("POST", "/api/designs", body);
    this.onOpenDesign(design.id);
  }

  async _createStudy() {
    clearMessage();
    const body = {
      name: this.studyName.value,
      world: this.studyWorld.value,
      acquisitions: this.acquisitionBoxes.filter((b) => b.checked).map((b) => b.value),
      rounds: Number(this.rounds.value),
      participants: Number(this.participants.value),
      mode: this.studyMode.value,
      statements: this.statements.value
        .split("\n")
        .map((line) => line.trim())
        .filter(Boolean),
    };
    body.session = { ...this.studySizes() };
    if (this.studyPlanner.value) body.session.planner = this.studyPlanner.value;
    const study = await request("POST", "/api/studies", body);
    // Links with tokens come only in the answer that created the study: show them now.
    this.created = study;
    const { studies } = await request("GET", "/api/studies");
    this._showStudies(studies);
  }

  _showStudies(studies) {
    if (!studies.length) {
      this.studiesBox.replaceChildren(el("p", { class: "quiet", text: "No studies yet." }));
      return;
    }
    this.studiesBox.replaceChildren(...studies.map((study) => this._study(study)));
  }

  _study(study) {
    const created = this.created && this.created.id === study.id ? this.created : null;
    const refresh = el("button", { type: "button", class: "refresh-study", text: "Refresh progress" });
    const box = el("div", { class: "study", "data-study-id": study.id });
    const fill = (data) => {
      const links = new Map((created ? created.participants : []).map((p) => [p.id, p.link]));
      box.replaceChildren(
        el("h3", { text: `${data.name} (${data.world}, ${data.acquisitions.join(" / ")}, ${data.rounds} rounds)` }),
        table(
          "Participants",
          ["participant", "order", "link", "progress"],
          data.participants.map((p) => {
            const href = links.has(p.id) ? safeLink(links.get(p.id)) : null;
            const link = href
              ? el("a", { href, class: "participant-link", text: href })
              : el("span", { class: "quiet", text: "shown once, when created" });
            const progress = p.progress;
            const where = !progress
              ? "–"
              : progress.done
                ? "done"
                : progress.step
                  ? `step ${progress.step.index + 1} of ${progress.num_steps} (${progress.step.kind}, block ${progress.step.block_label})`
                  : "not started";
            return [p.id, p.order.join(" → "), link, where];
          }),
          { class: "participants" },
        ),
        refresh,
      );
    };
    refresh.addEventListener("click", () => {
      request("GET", `/api/studies/${encodeURIComponent(study.id)}`).then(fill).catch(showError);
    });
    fill(created || study);
    if (!created) refresh.click(); // the list has no progress: ask for this study's
    return box;
  }
}
