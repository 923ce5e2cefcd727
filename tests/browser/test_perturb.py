"""Push by mouse in Debian's Chromium: a drag on the 3D body pushes the pendulum (issue 10, item 5).

The drag is real pointer input in the 3D view's iframe; the checks are on the server's
record of the run: the push events, the exported CSV's ``push_force``, and a replay of the
exported configuration, which must give the same CSV byte for byte and, without the drag's
events, a different theta1.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from iwip_lab.cli import main as cli
from sim_core.engine import layout as Lo
from sim_core.engine.simulation import replay

from .conftest import LabServer, body_pixels, new_session
from .test_lab import url, wait_body, wait_server


def test_drag_on_the_body_pushes_it_is_in_the_csv_and_replays_exactly(
    lab: LabServer, open_page: Any, tmp_path: Path
) -> None:
    sid = new_session(lab, preset="sim-s1-case1", reading="lab-choices", start=True, params={"init.theta1": 0.0})
    page, console = open_page(url(lab, sid, view3d=True))
    shot_path = wait_body(page, "perturb-before", min_pixels=300)
    pts = body_pixels(shot_path)
    box = page.get_by_test_id("viewer-3d").bounding_box()
    upper = pts[pts[:, 1] <= np.percentile(pts[:, 1], 30)]  # grab the body's upper part
    gx, gy = np.median(upper, axis=0)
    x0, y0 = box["x"] + float(gx), box["y"] + float(gy)
    page.mouse.move(x0, y0)
    page.mouse.down()
    for i in range(1, 7):  # drag to the right (+x in the view): a positive force
        page.mouse.move(x0 + 12 * i, y0)
        page.wait_for_timeout(40)
    page.wait_for_timeout(400)  # hold
    shot_held = Path(shot_path).with_name("perturb-held.png")
    page.screenshot(path=str(shot_held), clip=box)
    page.mouse.up()

    def drag_events(info: dict[str, Any]) -> list[dict[str, Any]]:
        with lab.client() as client:
            doc = client.get(f"/api/sessions/{sid}/config").json()
        return [e for e in doc["events"] if "perturb.force" in e["changes"]]

    wait_server(lab, sid, lambda i: any(e["changes"]["perturb.force"] == 0.0 for e in drag_events(i)), timeout=10)
    with lab.client() as client:
        assert client.post(f"/api/sessions/{sid}/control", json={"action": "pause"}).status_code == 200
        wait_server(lab, sid, lambda i: i["state"] == "paused")
        doc = client.get(f"/api/sessions/{sid}/config").json()
        exported = client.get(f"/api/sessions/{sid}/export.csv").content
    held = [e for e in doc["events"] if "perturb.force" in e["changes"]]
    assert held and all(e["kind"] == "push" for e in held)
    forces = [e["changes"]["perturb.force"] for e in held]
    assert max(forces) > 0.0 and forces[-1] == 0.0, forces
    heights = {e["changes"]["perturb.height"] for e in held if "perturb.height" in e["changes"]}
    assert heights and all(0.0 < h < 1.0 for h in heights), heights  # grabbed on the body, above the pivot

    rows = list(csv.reader(io.StringIO(exported.decode())))
    push = np.array([float(r[Lo.L["push_force"]]) for r in rows[1:]])
    first, last = held[0]["step"], held[-1]["step"]
    assert push[:first].max() == 0.0 and push[first:last].max() > 0.0 and push[last:].max() == 0.0

    # the replay of the exported configuration gives the same CSV, byte for byte
    run_json = tmp_path / "run.json"
    run_json.write_text(json.dumps(doc))
    out = tmp_path / "replayed.csv"
    assert cli.main(["simulate", "--replay", str(run_json), "--out", str(out)]) == 0
    assert out.read_bytes() == exported
    # and the drag is what moved theta1: without its events the run stays put
    free = replay({**doc, "events": [e for e in doc["events"] if "perturb.force" not in e["changes"]]})
    theta1 = np.array([float(r[Lo.L["theta1"]]) for r in rows[1:]])
    moved = np.abs(theta1[first:] - free.log[first:, Lo.L["theta1"]]).max()
    assert moved > 5e-3, f"the drag moved theta1 by only {moved:.2e} rad"
    # viser's own client logs this while it handles a drag (its pointer listeners); nothing else may appear
    viser_drag_note = "Unable to preventDefault inside passive event listener invocation."
    assert [e for e in console.errors if viser_drag_note not in e] == []
