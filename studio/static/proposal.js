// Why an environment was proposed: its score (expected information gain ± standard error for
// max_info), the features it targets (largest relative spread of the posterior samples' plans) and
// the spreads per feature. The fan of the samples' trajectories is drawn on the scene (scene.js).

import { el, formatNumber, table } from "./dom.js";

const SCORE_NAMES = {
  max_info: "expected information gain",
  random: "score (a random proposal)",
  difficult: "difficulty",
  violations: "expected violations",
};

/** Fill `box` (#proposal) with the reason of `proposal` (or a hint when there is none);
 * `blinded`: leave out the acquisition's name (study participants). */
export function renderProposal(box, proposal, blinded) {
  if (!proposal) {
    box.replaceChildren(
      el("h2", { text: "Next environment" }),
      el("p", { class: "quiet", text: "Submit your proxy to get the next environment and the reason for it." }),
    );
    return;
  }
  const scoreName = blinded ? "score" : SCORE_NAMES[proposal.acquisition] || `score (${proposal.acquisition})`;
  const targets = proposal.targets.length ? proposal.targets.join(", ") : "none (the samples' plans agree)";
  const spreads = [...proposal.spreads].sort((a, b) => b.relative_spread - a.relative_spread);
  box.replaceChildren(
    el("h2", { text: `Why ${proposal.environment_id}` }),
    blinded ? null : el("p", { class: "acquisition", text: `Proposed by ${proposal.acquisition}.` }),
    el(
      "p",
      { id: "proposal-score" },
      `${scoreName}: ${formatNumber(proposal.score)} ± ${formatNumber(proposal.standard_error)}`,
    ),
    el("p", {}, "Targets (where the posterior's plans disagree most): ", el("strong", { id: "proposal-targets", text: targets })),
    el("p", {
      class: "quiet",
      text: `Thin lines: the plans of ${proposal.samples.length} posterior samples on this environment.`,
    }),
    spreads.length
      ? table(
          "Spread of the samples' feature sums",
          ["feature", "mean", "sd", "relative spread"],
          spreads.map((row) => [
            row.feature,
            formatNumber(row.mean),
            formatNumber(row.sd),
            el("meter", { min: 0, max: 1, value: row.relative_spread, title: formatNumber(row.relative_spread) }, formatNumber(row.relative_spread)),
          ]),
          { class: "spreads" },
        )
      : null,
  );
}
