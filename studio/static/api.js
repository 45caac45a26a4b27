// The studio's HTTP API (docs/studio-api.md): JSON with the Bearer token, and server-sent events
// read over fetch (EventSource can neither POST nor send an Authorization header).

const TOKEN_KEY = "ard-studio-token";
let pending = 0;

/** A refused request: the HTTP status, the server's message and the offending field (or null). */
export class ApiError extends Error {
  constructor(status, message, field = null) {
    super(message);
    this.status = status;
    this.field = field;
  }
}

/** The fragment's parameters (#token=...&design=...). */
export function fragment() {
  return new URLSearchParams(location.hash.slice(1));
}

/** Take the token out of the address (kept in sessionStorage, so a reload keeps it and the
 * address can be shown or shared without it); returns the token, or null. */
export function takeToken() {
  const params = fragment();
  const token = params.get("token");
  if (token) {
    sessionStorage.setItem(TOKEN_KEY, token);
    params.delete("token");
    const rest = params.toString();
    history.replaceState(null, "", location.pathname + location.search + (rest ? `#${rest}` : ""));
  }
  return sessionStorage.getItem(TOKEN_KEY);
}

function busy(delta) {
  pending += delta;
  document.body.toggleAttribute("data-busy", pending > 0);
}

function headers(body, accept) {
  const result = { Authorization: `Bearer ${sessionStorage.getItem(TOKEN_KEY) || ""}`, Accept: accept };
  if (body !== undefined) result["Content-Type"] = "application/json";
  return result;
}

async function refusal(response) {
  let message = `${response.status} ${response.statusText}`;
  let field = null;
  try {
    const answer = await response.json();
    if (answer && answer.error) {
      message = String(answer.error.message ?? message);
      field = answer.error.field ?? null;
    } else if (answer && typeof answer.detail === "string") {
      message = answer.detail;
    }
  } catch {
    // not JSON: keep the status line
  }
  return new ApiError(response.status, message, field);
}

/** One JSON request; resolves to the answer's JSON, rejects with ApiError. */
export async function request(method, path, body = undefined) {
  busy(1);
  try {
    let response;
    try {
      response = await fetch(path, {
        method,
        headers: headers(body, "application/json"),
        body: body === undefined ? undefined : JSON.stringify(body),
      });
    } catch (error) {
      throw new ApiError(0, `the studio cannot be reached (${error.message})`);
    }
    if (!response.ok) throw await refusal(response);
    return response.status === 204 ? null : await response.json();
  } finally {
    busy(-1);
  }
}

/** An authenticated binary download (a PNG) as a data: URL (the studio's content security
 * policy allows data: images, not blob: ones). */
export async function dataUrl(path) {
  busy(1);
  try {
    const response = await fetch(path, { headers: headers(undefined, "*/*") });
    if (!response.ok) throw await refusal(response);
    const blob = await response.blob();
    return await new Promise((resolve, reject) => {
      const reader = new FileReader();
      reader.onload = () => resolve(reader.result);
      reader.onerror = () => reject(new ApiError(0, "the picture could not be read"));
      reader.readAsDataURL(blob);
    });
  } finally {
    busy(-1);
  }
}

/** Parse text/event-stream blocks ("event: x\ndata: {...}\n\n") from a stream of text. */
function* parseEvents(buffer) {
  for (const block of buffer) {
    let event = "message";
    const data = [];
    for (const line of block.split(/\r?\n/)) {
      if (line.startsWith(":")) continue; // a comment (keep-alive)
      const colon = line.indexOf(":");
      const name = colon < 0 ? line : line.slice(0, colon);
      const value = colon < 0 ? "" : line.slice(colon + 1).replace(/^ /, "");
      if (name === "event") event = value;
      else if (name === "data") data.push(value);
    }
    if (data.length) yield { event, data: data.join("\n") };
  }
}

/** POST `body` and read the answer's server-sent events, calling onEvent(name, json) for each;
 * an `error` event rejects with ApiError. Resolves when the stream ends. */
export async function stream(path, body, onEvent) {
  busy(1);
  try {
    let response;
    try {
      response = await fetch(path, {
        method: "POST",
        headers: headers(body, "text/event-stream"),
        body: JSON.stringify(body),
      });
    } catch (error) {
      throw new ApiError(0, `the studio cannot be reached (${error.message})`);
    }
    if (!response.ok) throw await refusal(response);
    const reader = response.body.pipeThrough(new TextDecoderStream()).getReader();
    try {
      await readEvents(reader, response.status, onEvent);
    } catch (error) {
      reader.cancel().catch(() => {});
      throw error;
    }
  } finally {
    busy(-1);
  }
}

/** Read a stream of events to its end (an `error` event rejects). */
async function readEvents(reader, status, onEvent) {
  let text = "";
  for (;;) {
    const { value, done } = await reader.read();
    if (value) text += value;
    const blocks = text.split(/\r?\n\r?\n/);
    text = done ? "" : blocks.pop();
    for (const { event, data } of parseEvents(blocks)) {
      const payload = JSON.parse(data);
      if (event === "error") {
        const error = payload.error || payload;
        throw new ApiError(status, String(error.message ?? "the proposal failed"), error.field ?? null);
      }
      onEvent(event, payload);
    }
    if (done) break;
  }
}
