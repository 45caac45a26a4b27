// The history: every environment answered, with the proxy it was answered with; a click shows that
// environment again with that proxy's plan.

import { el, formatNumber } from "./dom.js";

/** Fill `list` (an <ol id="history">) with one button per answer; onSelect(answer, index). */
export function renderHistory(list, answers, selected, onSelect) {
  if (!answers.length) {
    list.replaceChildren(el("li", { class: "quiet", text: "No answers yet." }));
    return;
  }
  list.replaceChildren(
    ...answers.map((answer, i) => {
      const environmentId = answer.environment_ids[answer.environment_ids.length - 1] || "";
      const weights = Object.entries(answer.proxy)
        .map(([feature, weight]) => `${feature} ${formatNumber(weight)}`)
        .join(", ");
      const extra = answer.add_feature ? ` (added ${answer.add_feature})` : "";
      const button = el(
        "button",
        {
          type: "button",
          class: "history-item",
          "data-environment-id": environmentId,
          "data-index": i,
          "aria-pressed": selected === i ? "true" : "false",
          onclick: () => onSelect(answer, i),
        },
        el("span", { class: "history-round", text: `Round ${i + 1}` }),
        el("span", { class: "history-environment", text: environmentId + extra }),
        el("span", { class: "history-proxy", text: weights }),
      );
      return el("li", {}, button);
    }),
  );
}
