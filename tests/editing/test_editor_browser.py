"""End-to-end test of the browser editor in Debian's headless Chromium, driven by Playwright.

Loads the page, selects a shape with the page's dropdown, edits numerically (handle index + target +
"Apply edit"), checks the updated mesh in the page (mesh version) and in the server's state (version and
vertex hash), uploads an invalid file through the page's file input and checks the error shown, sets the
upload's axes (y up, nose +z) and uploads a real y-up mesh shipped by an installed package, checks that it
was read in those axes with its fit to the collection shown, edits it, and saves a screenshot (tmp_path/editor.png, copied to test-artifacts/editor.png at the repository root).

Needs /usr/bin/chromium (apt-get install chromium) and the playwright Python package; nothing is
downloaded (never `playwright install`). Skips with the reason when either is missing
(EDITOR_TEST_CHROMIUM overrides the browser path), unless SHAPE_EDIT_REQUIRE_BROWSER=1 (CI sets it,
.ci/run): then a missing requirement fails the test with the same reason.
"""

from __future__ import annotations

import importlib.util
import os
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

CHROMIUM = os.environ.get("EDITOR_TEST_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--use-gl=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--headless",
]
REPO = Path(__file__).resolve().parents[2]
TIMEOUT_MS = 60_000


def _requirements_missing() -> str | None:
    if not os.path.exists(CHROMIUM):
        return f"{CHROMIUM} not found (install Debian's chromium: apt-get install -y chromium)"
    if importlib.util.find_spec("playwright") is None:
        return "the playwright Python package is not installed (pip install playwright; no browser download needed)"
    if importlib.util.find_spec("viser") is None:
        return "viser is not installed (pip install viser==1.1.1)"
    return None


#: Set (to anything but "" or "0") where the browser test must run: a missing requirement fails it instead of
#: skipping it.
REQUIRE_BROWSER = os.environ.get("SHAPE_EDIT_REQUIRE_BROWSER", "") not in ("", "0")
_MISSING = _requirements_missing()
# Checked before any fixture runs, so a machine without the browser builds nothing.
pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(
        _MISSING is not None and not REQUIRE_BROWSER,
        reason=f"browser test skipped: {_MISSING} (SHAPE_EDIT_REQUIRE_BROWSER=1 makes this a failure)",
    ),
]


def _require_browser() -> None:
    """Fail with the reason where a requirement is missing (reached only under SHAPE_EDIT_REQUIRE_BROWSER)."""
    if _MISSING is not None:
        pytest.fail(f"SHAPE_EDIT_REQUIRE_BROWSER is set and the browser test cannot run: {_MISSING}", pytrace=False)


@pytest.fixture
def app(tiny_editor, tmp_path):
    from editing.editor import EditorApp
    from editing.editor_session import EditorSession, EditorSettings

    # The tiny model is barely trained: mesh at its median decoded value so the mesh is not empty.
    level = float(np.median(tiny_editor.decode_sdf(tiny_editor.encode(0), tiny_editor.uniform_positions)))
    session = EditorSession(
        tiny_editor,
        tmp_path / "run",
        EditorSettings(level=level, preview_resolution=32, max_rounds=3),
        max_upload_mb=1.0,
    )
    app = EditorApp(session, port=0, verbose=False)
    assert app.wait_idle(60)
    yield app
    app.stop()


def _mesh_version(page) -> int:
    m = re.search(r"Mesh v(\d+)", page.inner_text("body"))
    assert m, "no 'Mesh vN' in the page"
    return int(m.group(1))


def _wait_text(page, pattern: str) -> None:
    page.wait_for_function("p => new RegExp(p).test(document.body.innerText)", arg=pattern, timeout=TIMEOUT_MS)


def _row_inputs(page, label: str):
    """The input(s) of the viser GUI row labelled `label` (one for text/number, three for a vector)."""
    row = page.locator("label", has_text=re.compile(f"^{re.escape(label)}$"))
    return row.locator("xpath=ancestor::div[contains(@class,'mantine-Flex-root')][1]").locator("input")


def _select_shape(page, shape_id: str, version: int) -> None:
    """Pick a shape in the page's Shape dropdown and wait for mesh version `version` of it."""
    page.get_by_label("Shape", exact=True).click()
    page.get_by_role("option", name=shape_id, exact=True).click()
    _wait_text(page, rf"Mesh v{version} · {re.escape(shape_id)}")


def _numeric_edit(page, index: int, target: np.ndarray, current: np.ndarray) -> None:
    """Type a handle index and target into the page and press "Apply edit"."""
    field = page.get_by_label("Handle index", exact=True)
    field.fill(str(index))
    field.press("Tab")
    inputs = _row_inputs(page, "Target")
    assert inputs.count() == 3
    page.wait_for_function(  # the server fills the target with the handle's position
        "([id, v]) => Math.abs(parseFloat(document.getElementById(id).value) - v) < 0.006",
        arg=[inputs.nth(0).get_attribute("id"), float(np.clip(current[0], -1.1, 1.1))],
    )
    for i in range(3):
        inputs.nth(i).fill(f"{target[i]:.3f}")
        inputs.nth(i).press("Tab")
    page.wait_for_timeout(300)  # let the last value reach the server before the click
    page.get_by_role("button", name="Apply edit").click()


def _close_notifications(page) -> None:
    buttons = page.locator(".mantine-Notification-closeButton")
    for i in reversed(range(buttons.count())):
        buttons.nth(i).click()
    page.wait_for_timeout(500)


def _pick(page, label: str, option: str) -> None:
    """Choose an option of the page's dropdown labelled `label`."""
    page.get_by_label(label, exact=True).click()
    page.get_by_role("option", name=option, exact=True).click()


def test_editor_in_browser(request, tmp_path):
    _require_browser()  # before the app (and the tiny run it needs) is built
    from playwright.sync_api import sync_playwright

    from geometry.axes import up_rotation

    airplane = request.getfixturevalue("sample_airplane")  # as shipped: y up, nose +z
    plane = airplane.export(file_type="ply")
    app = request.getfixturevalue("app")
    ses = app.session
    ids = ses.shape_ids
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.set_default_timeout(TIMEOUT_MS)
            page.goto(app.url)
            _wait_text(page, rf"Mesh v1 · {ids[0]}")

            # Select a shape with the page's dropdown.
            _select_shape(page, ids[2], 2)
            assert ses.shape_name == ids[2]
            version, vhash, handles = ses.mesh_version, ses.mesh_hash, ses.handles.copy()
            assert _mesh_version(page) == version == 2

            # Edit numerically: handle 3 moves +0.25 in y.
            target = np.clip(handles[3] + np.array([0.0, 0.25, 0.0]), -1.0, 1.0)
            _numeric_edit(page, 3, target, handles[3])
            _wait_text(page, rf"Mesh v{version + 1} ")
            status = _row_inputs(page, "Status").first
            page.wait_for_function("el => /^edited: \\d+ rounds?,/.test(el.value)", arg=status.element_handle())
            assert app.wait_idle(30)
            assert ses.mesh_version == version + 1 and ses.mesh_hash != vhash
            assert not np.array_equal(ses.handles, handles)
            assert ses.last_edit is not None and list(ses.last_edit.trajectory[0]["distance_to_target"]) == [3]
            requested = np.asarray(ses.last_edit.trajectory[1]["requested"][3])
            assert np.linalg.norm(requested - handles[3]) == pytest.approx(
                min(0.075, np.linalg.norm(target - handles[3])), abs=0.02
            )

            # An invalid upload through the page's file input: an error in the page, server state kept.
            page.locator("input[type=file]").set_input_files(
                files=[{"name": "broken.obj", "mimeType": "text/plain", "buffer": b"\x00\xffnot a mesh at all\n"}]
            )
            _wait_text(page, r"Error:.*broken\.obj")
            assert app.wait_idle(30)
            assert ses.shape_name == ids[2] and ses.mesh_version == version + 1
            assert _mesh_version(page) == version + 1

            # A y-up mesh (nose +z) uploaded with its axes set in the page, then edited.
            _close_notifications(page)
            _pick(page, "Up axis", "y")
            _pick(page, "Forward axis", "z")
            page.wait_for_timeout(300)  # let the choices reach the server before the upload
            page.locator("input[type=file]").set_input_files(
                files=[{"name": "plane.ply", "mimeType": "application/octet-stream", "buffer": plane}]
            )
            _wait_text(page, rf"Mesh v{version + 2} · upload:plane")
            assert app.wait_idle(60)
            assert ses.shape_name == "upload:plane" and (ses.upload.up_axis, ses.upload.forward_axis) == ("y", "z")
            np.testing.assert_array_equal(ses.upload.frame.rotation, up_rotation("y", "z", "y"))
            _wait_text(page, "fit to the training collection: handles")
            handles = ses.handles.copy()
            target = np.clip(handles[1] + np.array([0.0, 0.0, 0.2]), -1.0, 1.0)
            _numeric_edit(page, 1, target, handles[1])
            _wait_text(page, rf"Mesh v{version + 3} ")
            assert app.wait_idle(30)
            assert ses.shape_name == "upload:plane" and ses.mesh_version == version + 3
            assert list(ses.last_edit.trajectory[0]["distance_to_target"]) == [1]
            page.wait_for_timeout(1000)  # let the renderer draw the latest mesh
            shot = tmp_path / "editor.png"
            page.screenshot(path=str(shot))
        finally:
            browser.close()
    assert shot.stat().st_size > 10_000
    artifacts = REPO / "test-artifacts"
    artifacts.mkdir(exist_ok=True)
    shutil.copyfile(shot, artifacts / "editor.png")


def make_screenshot(run_dir: str, out: str, shape: str | None, handle: int, delta: str, level: float) -> None:
    """Screenshot of the editor on a real run after one numeric edit (the README's docs/editor.png)."""
    from playwright.sync_api import sync_playwright

    from editing.editor import EditorApp
    from editing.editor_session import EditorSession, EditorSettings

    reason = _requirements_missing()
    if reason:
        raise SystemExit(reason)
    session = EditorSession.from_run(run_dir, settings=EditorSettings(level=level))
    shape = shape or session.shape_ids[0]
    app = EditorApp(session, port=0, initial_shape=shape, verbose=False)
    try:
        assert app.wait_idle(120)
        handles = session.handles.copy()
        target = np.clip(handles[handle] + np.array([float(v) for v in delta.split(",")]), -1.1, 1.1)
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1400, "height": 860})
            page.set_default_timeout(TIMEOUT_MS)
            page.goto(app.url)
            _wait_text(page, rf"Mesh v1 · {re.escape(shape)}")
            _numeric_edit(page, handle, target, handles[handle])
            _wait_text(page, r"Mesh v2 ")
            assert app.wait_idle(120)
            _close_notifications(page)
            page.wait_for_timeout(1500)
            page.screenshot(path=out)
            browser.close()
        print(f"wrote {out}: {session.summary()}")
    finally:
        app.stop()


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description="screenshot of the editor on a run (docs/editor.png)")
    parser.add_argument("run")
    parser.add_argument("out")
    parser.add_argument("--shape", default=None)
    parser.add_argument("--handle", type=int, default=0)
    parser.add_argument("--delta", default="0,0,0.2", help="target offset x,y,z from the handle")
    parser.add_argument("--level", type=float, default=0.0)
    a = parser.parse_args()
    make_screenshot(a.run, a.out, a.shape, a.handle, a.delta, a.level)
