// Signing in: the dashboard asks for a token once and trades it for a session cookie (POST
// /api/v1/session: HttpOnly, SameSite=Strict, so the page's scripts never hold the token and
// its event streams carry the cookie). A 401 later (the session ended, its token was revoked)
// brings the form back; signing in again reloads the page.

import { ApiError, api } from "./api.js";
import { $, setText } from "./util.js";

/** The session's {name, role}, once there is one (asks with the sign-in form if need be). */
export async function signIn() {
  try {
    return await api("/session");
  } catch (e) {
    if (!(e instanceof ApiError) || e.status !== 401) throw e;
  }
  return await askForToken(false);
}

function askForToken(again) {
  const dialog = $("#signin");
  const form = $("#signin-form");
  const error = $("#signin-error");
  setText($("#signin-why"), again
    ? "Your session has ended (it expired, you signed out, or its token was revoked)."
    : "This farm needs a token. `rayfarm up` printed one (and keeps it in its data folder as admin.token); an admin makes more with `rayfarm token create NAME`.");
  error.hidden = true;
  dialog.hidden = false;
  $("#signin-token").focus();
  return new Promise((resolve) => {
    form.onsubmit = async (ev) => {
      ev.preventDefault();
      const token = $("#signin-token").value.trim();
      if (!token) return;
      try {
        const me = await api("/session", {
          method: "POST",
          headers: { "Content-Type": "application/json" },
          body: JSON.stringify({ token }),
        });
        $("#signin-token").value = "";
        dialog.hidden = true;
        if (again) location.reload();
        else resolve(me);
      } catch (e) {
        error.hidden = false;
        setText(error, e.status === 401 ? "That token is not valid (unknown or revoked)." : e.message);
      }
    };
  });
}

let asking = false;
/** After a 401 from any call: the session is gone; ask again (once). */
export function sessionEnded() {
  if (asking) return;
  asking = true;
  askForToken(true);
}

/** Show who is signed in, and the sign-out button. */
export function showSession(me) {
  setText($("#me"), `${me.name} (${me.role})`);
  $("#me-box").hidden = false;
  $("#signout").addEventListener("click", async () => {
    try { await api("/session", { method: "DELETE" }); } catch (e) { /* gone already */ }
    location.reload();
  });
}
