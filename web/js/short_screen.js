// A short desktop screen with a tool open (web/css/short_screen.css): the plots take the 3D
// view's place, next to the tool and the sliders it unlocks; the 3D steps aside.
//
// "Short" is SHORT_SCREEN below (>= 1200 px wide, under 1000 px tall). When a tool opens on
// such a screen with the 3D shown, the 3D is hidden (unloaded, as with its Hide button) and
// its header stays under the run card; its Show button brings it back there as a small view.
// When the tool closes or the window grows, a 3D this module hid comes back.
//
// Also, on every screen whose controls column scrolls inside: when the wizard opens or its
// step unlocks other sliders, the column scrolls (the page does not) to bring them into view.

export const SHORT_SCREEN = "(min-width: 1200px) and (max-height: 999.98px)";

/**
 * Watch the drawer (body.drawer-open) and the screen's size.
 * `setViewer(show)` shows or hides the 3D (web/js/main.js); `viewerShown()` says which it is.
 */
export function initShortScreen({ setViewer, viewerShown }) {
  const short = window.matchMedia(SHORT_SCREEN);
  const toggle = document.getElementById("toggle-3d");
  let compact = false; // a tool open on a short screen
  let stepped = false; // the 3D was hidden by this module, not by the user

  const update = () => {
    const now = short.matches && document.body.classList.contains("drawer-open");
    if (now !== compact) {
      compact = now;
      if (compact && viewerShown()) {
        stepped = true;
        setViewer(false);
      } else if (!compact && stepped) {
        stepped = false;
        if (!viewerShown()) setViewer(true);
      }
    }
    const why = compact && !viewerShown() ? "the 3D steps aside for the plots while a tool is open on a short screen" : "";
    if (toggle.title !== why) toggle.title = why;
  };
  toggle.addEventListener("click", () => {
    stepped = false; // the user's choice from now on
  });
  short.addEventListener("change", update);
  new MutationObserver(update).observe(document.body, { attributes: true, attributeFilter: ["class"] });
  update();
}

const GAP_PX = 8; // room kept above the first unlocked row, px

/** Scroll the controls column (not the page) so that the wizard's unlocked rows are in view. */
function revealUnlocked() {
  const column = document.getElementById("controls");
  const rows = [...column.querySelectorAll(".param.wizard-unlocked")];
  if (!rows.length || !["auto", "scroll"].includes(getComputedStyle(column).overflowY)) return;
  const view = column.getBoundingClientRect();
  const top = rows[0].getBoundingClientRect().top;
  const bottom = rows[rows.length - 1].getBoundingClientRect().bottom;
  if (top >= view.top && bottom <= view.bottom) return; // already in view: leave it
  column.scrollTop += top - view.top - GAP_PX;
}

/** Bring the wizard's unlocked sliders into view when the wizard opens or its step changes. */
export function initRevealUnlocked() {
  let shown = ""; // the unlocked keys last revealed, while the wizard is open
  const update = () => {
    const open = document.getElementById("drawer").dataset.tool === "wizard";
    const keys = [...document.querySelectorAll("#controls .param.wizard-unlocked")].map((r) => r.dataset.key).join(" ");
    const now = open ? keys : "";
    if (now === shown) return;
    shown = now;
    if (now) revealUnlocked();
  };
  const rows = { attributes: true, attributeFilter: ["class"], subtree: true };
  new MutationObserver(update).observe(document.getElementById("controls"), rows);
  new MutationObserver(update).observe(document.getElementById("drawer"), { attributes: true, attributeFilter: ["data-tool"] });
  update();
}
