// A phone's Plots / 3D / Gains switcher (web/css/phone.css): on a screen under 700 px wide the
// page is one column, and the switcher picks what comes first. "3D": the 3D view, the run
// card, the tool, the controls, the plots (everything, in that order); "Plots": the plots
// first (the 3D hidden); "Gains": the plots pinned at the top of the screen (sticky, scrolling
// inside) over the gains card, so that a slider and the plot it moves are on one screen.
// The choice is remembered (localStorage); `window.iwipLab.setPhoneView(name)` sets it.

export const PHONE = "(max-width: 699.98px)";
export const PHONE_VIEWS = ["plots", "3d", "gains"];
const STORE = "iwip-phone-view";

function stored() {
  try {
    const v = localStorage.getItem(STORE);
    return PHONE_VIEWS.includes(v) ? v : "3d";
  } catch {
    return "3d"; // storage refused: the first view
  }
}

/** Wire the switcher (#phone-views) of the page `lab`. */
export function initPhoneViews(lab) {
  const nav = document.getElementById("phone-views");
  const stage = document.getElementById("stage");
  const phone = window.matchMedia(PHONE);
  let view = stored();

  const sync = () => {
    const on = phone.matches;
    nav.hidden = !on;
    if (on) document.body.dataset.phoneView = view;
    else delete document.body.dataset.phoneView;
    stage.hidden = on && view !== "3d"; // the attribute, not CSS: hidden on purpose
    for (const b of nav.querySelectorAll("button[data-view]")) b.setAttribute("aria-pressed", String(b.dataset.view === view));
  };
  lab.setPhoneView = (name) => {
    if (!PHONE_VIEWS.includes(name)) return false;
    view = name;
    try {
      localStorage.setItem(STORE, view);
    } catch {
      // no storage: the choice lasts for this page
    }
    sync();
    window.scrollTo(0, 0);
    return true;
  };
  nav.addEventListener("click", (e) => {
    const b = e.target.closest("button[data-view]");
    if (b) lab.setPhoneView(b.dataset.view);
  });
  phone.addEventListener("change", sync);
  sync();
}
