// The studio's page: reads the token from the address (#token=..., then kept in sessionStorage),
// finds out who is calling and shows their view: admin (worlds, designs, studies), design
// (#design=ID) or participant (the study's current step).

import { ApiError, fragment, request, takeToken } from "./api.js";
import { AdminView } from "./admin.js";
import { DesignView } from "./design.js";
import { clearMessage, showError } from "./message.js";
import { ParticipantView } from "./study.js";

const ROLE_KEY = "ard-studio-role";
const main = document.getElementById("main");
let current = null;

function setView(view) {
  document.body.dataset.view = view;
  if (view !== "participant") delete document.body.dataset.step;
  document.getElementById("nav").hidden = view === "participant";
}

/** "admin" or "participant", asked once per token. */
async function role(fresh) {
  const known = sessionStorage.getItem(ROLE_KEY);
  if (known && !fresh) return known;
  const who = (await request("GET", "/api/caller")).role;
  sessionStorage.setItem(ROLE_KEY, who);
  return who;
}

async function route() {
  if (current && current.close) current.close();
  current = null;
  const hadToken = sessionStorage.getItem("ard-studio-token");
  const fresh = fragment().has("token");
  const token = takeToken();
  if (!token) {
    setView("none");
    main.replaceChildren();
    showError(new Error("No token: open the address `ard studio` printed (it ends in #token=...)."));
    return;
  }
  if (fresh || !hadToken) sessionStorage.removeItem(ROLE_KEY);
  clearMessage();
  try {
    const who = await role(fresh);
    const designId = fragment().get("design");
    if (who === "participant") {
      setView("participant");
      current = new ParticipantView(main);
    } else if (designId) {
      setView("design");
      current = new DesignView(main, designId, { role: "admin" });
    } else {
      setView("admin");
      current = new AdminView(main, (id) => {
        location.hash = `design=${encodeURIComponent(id)}`;
      });
    }
    await current.open();
  } catch (error) {
    if (error instanceof ApiError && error.status === 401) sessionStorage.removeItem(ROLE_KEY);
    showError(error);
  }
}

window.addEventListener("hashchange", () => route());
route();
