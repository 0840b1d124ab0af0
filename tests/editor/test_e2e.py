"""End-to-end: the editor page in Debian's Chromium (Playwright) against the local server.

Skipped when Playwright or /usr/bin/chromium is missing (``.ci/run`` installs both).
Set ``SHELLJAX_E2E_SHOTS=DIR`` to keep the screenshots.
"""

import io
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

import shelljax as sj
from shelljax.editor import EditorServer, Session

CHROMIUM = os.environ.get("SHELLJAX_CHROMIUM", "/usr/bin/chromium")
ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--use-gl=swiftshader",
    "--enable-unsafe-swiftshader",
]


@pytest.fixture(scope="module")
def editor(tmp_path_factory):
    sync_api = pytest.importorskip("playwright.sync_api")
    if not (os.path.exists(CHROMIUM) or shutil.which("chromium")):
        pytest.skip("no Chromium at /usr/bin/chromium")
    root = tmp_path_factory.mktemp("editor")
    # the size of test_session's sheet: the same compiled kernels when run together
    session = Session(sj.Scene.rectangle(nx=4, ny=6), path=root / "scene.json")
    srv = EditorServer(session, port=0).start()
    pw = sync_api.sync_playwright().start()
    try:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
    except Exception as e:  # a Chromium Playwright cannot drive: skip, not fail
        pw.stop()
        srv.stop()
        pytest.skip(f"cannot launch Chromium: {e}")
    page = browser.new_page(viewport={"width": 1300, "height": 820})
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(srv.url)
    page.wait_for_function(
        "window.shelljaxEditor && window.shelljaxEditor.x !== null", timeout=60_000
    )
    shots = Path(os.environ.get("SHELLJAX_E2E_SHOTS", root / "shots"))
    shots.mkdir(parents=True, exist_ok=True)
    yield page, session, root, shots, errors
    browser.close()
    pw.stop()
    srv.stop()


def not_blank(img: np.ndarray) -> bool:
    """More than 1 % of the pixels (h, w, 3) differ from the background, in > 20 colours."""
    px = img.reshape(-1, 3)
    colours, counts = np.unique(px, axis=0, return_counts=True)
    background = colours[np.argmax(counts)]
    drawn = np.abs(px.astype(int) - background).sum(1) > 12
    return len(colours) > 20 and drawn.mean() > 0.01


def shoot(page, shots, name):
    # let the views redraw what they hold now
    r = page.evaluate(
        "(() => { const e = window.shelljaxEditor; e.dirty = true; return e.renders; })()"
    )
    page.wait_for_function(f"window.shelljaxEditor.renders > {r}", timeout=10_000)
    assert_views_drawn(page, shots / f"{name}.png", name)


def assert_views_drawn(page, path, label):
    """Both canvases of ``page`` hold a picture (checked on one saved page screenshot)."""
    import matplotlib.image as mpimg

    # one page screenshot cropped to each canvas: an element screenshot can re-layout the
    # page, and a resized WebGL canvas is cleared until its next frame (seen on a cold CI)
    png = page.screenshot(path=str(path))
    img = (mpimg.imread(io.BytesIO(png), format="png")[..., :3] * 255).astype(np.uint8)
    for cid in ("view2d", "view3d"):
        b = page.locator(f"#{cid}").bounding_box()
        crop = img[int(b["y"]) : int(b["y"] + b["height"]), int(b["x"]) : int(b["x"] + b["width"])]
        assert not_blank(crop), f"{cid} is blank ({label})"


def state(page):
    return page.evaluate("window.shelljaxEditor.state")


def click_template(page, xy):
    sx, sy = page.evaluate(f"window.shelljaxEditor.templateScreen({json.dumps(list(xy))})")
    page.mouse.click(sx, sy)


def test_load_and_drag_in_3d(editor):
    page, session, _, shots, errors = editor
    shoot(page, shots, "1-loaded")
    node = session.scene.sheet.n_nodes // 2 + 2
    x0 = np.array(page.evaluate("window.shelljaxEditor.positions()")).reshape(-1, 3)
    sx, sy = page.evaluate(f"window.shelljaxEditor.nodeScreen({node})")
    page.mouse.move(sx, sy)
    page.mouse.down()
    for k in range(1, 11):
        page.mouse.move(sx, sy - 12 * k)
        page.wait_for_timeout(30)
    page.wait_for_function(
        f"(() => {{ const e = window.shelljaxEditor, p = e.positions();"
        f" return Math.abs(p[3 * {node} + 2] - {x0[node, 2]}) > 0.05; }})()",
        timeout=60_000,
    )
    shoot(page, shots, "2-dragging")
    page.mouse.up()
    page.wait_for_function("window.shelljaxEditor.state.drags.length === 0", timeout=10_000)
    # CTRL on release keeps the node where the mouse left it; undo takes it back
    sx, sy = page.evaluate(f"window.shelljaxEditor.nodeScreen({node})")
    page.mouse.move(sx, sy)
    page.mouse.down()
    for k in range(1, 6):
        page.mouse.move(sx + 10 * k, sy)
        page.wait_for_timeout(30)
    page.keyboard.down("Control")
    page.mouse.up()
    page.keyboard.up("Control")
    page.wait_for_function(
        "(() => { const d = window.shelljaxEditor.state.drags;"
        " return d.length === 1 && d[0].permanent; })()",
        timeout=10_000,
    )
    assert session.scene.drags[0].permanent
    page.click("#undo")
    page.wait_for_function("window.shelljaxEditor.state.drags.length === 0", timeout=10_000)
    assert not errors, errors


def test_cut_from_the_page_changes_topology(editor):
    page, session, _, shots, errors = editor
    n0 = len(state(page)["vertices"])
    page.click("#tool-cut")
    V = session.scene.sheet.vertices
    for node in (2, 2 + 5 * 3):  # bottom edge, middle column, up three rows
        click_template(page, V[node])
    page.wait_for_function("window.shelljaxEditor.state.cut_preview.length === 4", timeout=10_000)
    shoot(page, shots, "3-cut-preview")
    page.click("#cut-confirm")
    page.wait_for_function(f"window.shelljaxEditor.state.vertices.length > {n0}", timeout=10_000)
    assert session.scene.sheet.n_nodes == len(state(page)["vertices"]) > n0
    page.click("#reset")  # back to the (cut) flat sheet, so the 3D view shows it face-on
    page.wait_for_function("window.shelljaxEditor.x !== null", timeout=30_000)
    shoot(page, shots, "4-cut")
    assert not errors, errors


def test_pin_create_flip_undo_save_reload_and_errors(editor):
    page, session, root, shots, errors = editor
    page.click("#tool-pin")
    click_template(page, (0.3, 2.5))
    click_template(page, (1.8, 2.5))
    page.wait_for_function("window.shelljaxEditor.state.pins.length === 1", timeout=10_000)
    page.click("#tool-drag")
    click_template(page, (1.8, 2.5))  # select handle b
    page.click("#pin-flip")
    page.wait_for_function("window.shelljaxEditor.state.pins[0].b.flip === true", timeout=10_000)
    assert session.scene.pins[0].b.flip
    shoot(page, shots, "5-pin")
    page.click("#undo")
    page.wait_for_function("window.shelljaxEditor.state.pins[0].b.flip === false", timeout=10_000)
    # material slider (logarithmic around the start value): one decade up for kb
    page.eval_on_selector(
        "#mat-kb", "e => { e.value = '1'; e.dispatchEvent(new Event('change')); }"
    )
    page.wait_for_function(
        "Math.abs(window.shelljaxEditor.state.material.kb - 0.008) < 1e-9", timeout=10_000
    )
    assert session.scene.material.kb == pytest.approx(0.008)
    # a library error is shown and changes nothing
    page.click("#tool-pin")
    before = session.scene
    click_template(page, (-0.4, 1.5))  # beside the sheet
    click_template(page, (1.0, 1.0))
    page.wait_for_function(
        "document.getElementById('sj-error').textContent.includes('off the sheet')", timeout=10_000
    )
    assert session.scene is before
    # save, change, load the file back; then reload the page
    page.fill("#file-path", "saved.json")
    page.click("#save")
    page.wait_for_function(
        "window.shelljaxEditor.state.path.endsWith('saved.json')", timeout=10_000
    )
    assert json.loads((root / "saved.json").read_text())["pins"]
    page.click("#tool-drag")
    click_template(page, (0.3, 2.5))
    page.click("#pin-delete")
    page.wait_for_function("window.shelljaxEditor.state.pins.length === 0", timeout=10_000)
    page.click("#load")
    page.wait_for_function("window.shelljaxEditor.state.pins.length === 1", timeout=10_000)
    page.reload()
    page.wait_for_function(
        "window.shelljaxEditor && window.shelljaxEditor.state"
        " && window.shelljaxEditor.state.pins.length === 1 && window.shelljaxEditor.x !== null",
        timeout=30_000,
    )
    shoot(page, shots, "6-reloaded")
    assert not errors, errors


WIDGET_PAGE = """<!doctype html><div id="w"></div><script type="module">
import widget from "./editor.js";
const listeners = [];
const model = {  // a stand-in for anywidget's model: messages go to and from Python
  on(ev, cb) { if (ev === "msg:custom") listeners.push(cb); },
  send(m) { window.toPython(JSON.stringify(m)); },
};
window.fromPython = (m) => listeners.forEach((cb) => cb(m));
widget.render({ model, el: document.getElementById("w") });
</script>"""


def test_widget_front_end_in_the_browser(editor):
    pytest.importorskip("anywidget")
    from shelljax.editor import EditorWidget

    page, _, _, shots, _ = editor
    w = EditorWidget(sj.Scene.rectangle(nx=4, ny=6), simulate=False)
    outbox = []
    w.send = lambda content, buffers=None: outbox.append(content)
    wp = page.context.browser.new_page(viewport={"width": 1300, "height": 820})
    errors = []
    wp.on("pageerror", lambda e: errors.append(str(e)))
    url = page.url.split("?")[0] + "widget.html"
    wp.route(url, lambda route: route.fulfill(body=WIDGET_PAGE, content_type="text/html"))
    wp.expose_function("toPython", lambda s: w._on_msg(w, json.loads(s), []))

    def pump(js, timeout=20.0):  # forward Python's messages until the condition holds
        for _ in range(int(timeout / 0.05)):
            while outbox:
                wp.evaluate("m => window.fromPython(m)", json.loads(json.dumps(outbox.pop(0))))
            if wp.evaluate(js):
                return
            wp.wait_for_timeout(50)
        raise AssertionError(f"timed out waiting for {js}")

    try:
        wp.goto(url)
        ed = "document.getElementById('w').shelljaxEditor"
        pump(f"{ed} && {ed}.x !== null")
        wp.click("#tool-pin")
        for xy in ((0.3, 2.5), (1.8, 2.5)):
            sx, sy = wp.evaluate(f"{ed}.templateScreen({json.dumps(list(xy))})")
            wp.mouse.click(sx, sy)
            pump("true", 0.2)
        pump(f"{ed}.state.pins.length === 1")
        assert len(w.session.scene.pins) == 1
        pump(f"(() => {{ const e = {ed}; e.dirty = true; return true; }})()")
        wp.wait_for_timeout(200)
        assert_views_drawn(wp, shots / "7-widget.png", "widget")
        assert not errors, errors
    finally:
        wp.close()
        w.close()


def test_import_and_free_cut_from_the_page(editor):
    page, session, root, shots, errors = editor
    data = Path(__file__).resolve().parents[1] / "data"
    shutil.copy(data / "waterbomb.fold", root / "waterbomb.fold")
    ref = sj.read_fold(data / "waterbomb.fold", edge_length=0.2).scene
    page.fill("#file-path", "waterbomb.fold")
    page.fill("#import-h", "0.2")
    page.click("#import")
    n = ref.sheet.n_nodes
    page.wait_for_function(
        f"window.shelljaxEditor.state.vertices.length === {n} && window.shelljaxEditor.x !== null",
        timeout=30_000,
    )
    assert session.scene.creases == ref.creases
    # free cut: clicks are template points, not snapped to nodes; Esc cancels the preview
    page.click("#tool-freecut")
    line = [(0.5, -0.03), (0.8, 0.35), (1.2, 0.5)]  # in from the bottom edge
    for p in line:
        click_template(page, p)
    page.wait_for_function(
        "window.shelljaxEditor.state.polyline_preview.length === 3", timeout=10_000
    )
    assert session.scene.sheet.n_nodes == n  # a preview changes nothing
    shoot(page, shots, "8-free-cut-preview")
    page.keyboard.press("Escape")
    page.wait_for_function(
        "window.shelljaxEditor.state.polyline_preview.length === 0", timeout=10_000
    )
    assert session.polyline_preview == [] and session.scene.sheet.n_nodes == n
    for p in line:
        click_template(page, p)
    page.wait_for_function(
        "window.shelljaxEditor.state.polyline_preview.length === 3", timeout=10_000
    )
    drawn = np.array(state(page)["polyline_preview"])
    np.testing.assert_allclose(drawn, line, atol=0.02)  # within a pixel or two
    page.click("#cut-confirm")
    page.wait_for_function(f"window.shelljaxEditor.state.vertices.length > {n}", timeout=10_000)
    v = session.scene.sheet.vertices
    # the slit ends exactly where it was clicked: a node at the last drawn point
    assert np.abs(v - drawn[-1]).sum(1).min() < 1e-12
    assert session.polyline_preview == [] and len(state(page)["polyline_preview"]) == 0
    page.wait_for_function("window.shelljaxEditor.x !== null", timeout=30_000)
    shoot(page, shots, "9-free-cut")
    # a free cut across the first one is refused: the library's message, nothing changed
    before = session.scene
    for p in ((0.9, 0.1), (0.7, 0.6)):
        click_template(page, p)
    page.wait_for_function(
        "window.shelljaxEditor.state.polyline_preview.length === 2", timeout=10_000
    )
    page.keyboard.press("Enter")  # confirms, like the button
    page.wait_for_function(
        "document.getElementById('sj-error').textContent.includes('across an earlier cut')",
        timeout=10_000,
    )
    assert session.scene is before
    page.keyboard.press("Escape")
    page.wait_for_function(
        "window.shelljaxEditor.state.polyline_preview.length === 0", timeout=10_000
    )
    assert not errors, errors
