// The page's one message line: `#message[role=alert]`, always in the page (a live region must be
// there before its text changes to be announced) and empty when there is nothing to say. Errors
// carry the server's own message.

function node() {
  return document.getElementById("message");
}

/** Show an error (an ApiError or any Error) in the alert line. */
export function showError(error) {
  const message = node();
  const field = error && error.field ? ` (${error.field})` : "";
  message.textContent = `${error && error.message ? error.message : String(error)}${field}`;
  message.dataset.kind = "error";
}

/** Show a short notice (not an error). */
export function showNotice(text) {
  const message = node();
  message.textContent = text;
  message.dataset.kind = "notice";
}

export function clearMessage() {
  const message = node();
  message.textContent = "";
  delete message.dataset.kind;
}
