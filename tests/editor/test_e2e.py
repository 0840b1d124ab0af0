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
    """More than 1 % of the pixels (h, w, 3) differ from the background, in > 4 colours
    (the page draws software WebGL without antialiasing: a flat sheet has few shades)."""
    px = img.reshape(-1, 3)
    colours, counts = np.unique(px, axis=0, return_counts=True)
    background = colours[np.argmax(counts)]
    drawn = np.abs(px.astype(int) - background).sum(1) > 12
    return len(colours) > 4 and drawn.mean() > 0.01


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


# ---------------------------------------------------------------- issue 16: designer's fixes
def show(page, session, scene, x=None):
    """Load ``scene`` (and shape x) into the session from Python; wait until the page has it."""
    data = sj.io.to_dict(scene, state=x)
    r = session.handle({"type": "load", "scene": data})
    assert r["ok"], r
    page.wait_for_function(
        f"window.shelljaxEditor.state && window.shelljaxEditor.state.version >= {session.version}"
        " && window.shelljaxEditor.x !== null",
        timeout=30_000,
    )


def status_text(page) -> str:
    return page.text_content("#sj-status")


def error_text(page) -> str:
    return page.text_content("#sj-error")


def blur(page):
    """Take the keyboard focus off every control and canvas (as after a fresh load)."""
    page.evaluate("document.activeElement && document.activeElement.blur()")
    assert page.evaluate("document.activeElement === document.body")


def colour_pixels(page, cid, rgb, tol=40) -> int:
    """Pixels of canvas ``cid`` within ``tol`` (sum of |channel differences|) of ``rgb``."""
    import matplotlib.image as mpimg

    r = page.evaluate(
        "(() => { const e = window.shelljaxEditor; e.dirty = true; return e.renders; })()"
    )
    page.wait_for_function(f"window.shelljaxEditor.renders > {r}", timeout=10_000)
    png = page.screenshot()
    img = (mpimg.imread(io.BytesIO(png), format="png")[..., :3] * 255).astype(int)
    b = page.locator(f"#{cid}").bounding_box()
    crop = img[int(b["y"]) : int(b["y"] + b["height"]), int(b["x"]) : int(b["x"] + b["width"])]
    return int((np.abs(crop - np.array(rgb)).sum(-1) < tol).sum())


def test_status_says_settled_with_the_residual_and_the_checks(editor):
    page, session, _, shots, errors = editor
    scene = sj.Scene.rectangle(nx=4, ny=6).drag(3, (1.4, 0.3, 0.4), permanent=True)
    show(page, session, scene)
    for _ in range(600):  # the solver thread settles it
        if session.settled:
            break
        page.wait_for_timeout(100)
    assert session.settled  # the checks follow in their own thread
    page.wait_for_function(
        "document.getElementById('sj-status').textContent.includes('intersection-free')",
        timeout=30_000,
    )
    text = status_text(page)
    assert "settled, residual |g|" in text and "solving" not in text, text
    assert "converged" in text and "stable" in text, text
    page.wait_for_timeout(2000)  # and it stays so (no "solving…" after a while)
    assert "solving" not in status_text(page)
    shoot(page, shots, "10-settled")
    assert not errors, errors


def test_rotate_buttons_say_the_turn_they_store(editor):
    page, session, _, _, errors = editor
    show(page, session, sj.Scene.rectangle(nx=4, ny=6).add_pin((0.4, 2.5), (1.7, 2.5)))
    page.click("#tool-drag")
    click_template(page, (1.7, 2.5))
    page.wait_for_function("window.shelljaxEditor.sel !== null", timeout=10_000)
    for button in ("#pin-rotr", "#pin-rotl"):
        before = session.scene.pins[0].b.angle
        title = page.get_attribute(button, "title")
        sign = -1 if "−15°" in title else 1 if "+15°" in title else 0
        assert sign, title
        page.click(button)
        page.wait_for_function(
            f"Math.abs(window.shelljaxEditor.state.pins[0].b.angle - {before}) > 0.1",
            timeout=10_000,
        )
        turn = session.scene.pins[0].b.angle - before
        assert turn == pytest.approx(sign * np.pi / 12), (button, title, turn)
    assert not errors, errors


def test_keys_work_without_a_canvas_click_and_esc_clears_the_cut_preview(editor):
    page, session, _, _, errors = editor
    show(page, session, sj.Scene.rectangle(nx=4, ny=6))
    page.reload()  # a fresh page: no control has the focus
    page.wait_for_function(
        "window.shelljaxEditor && window.shelljaxEditor.x !== null", timeout=30_000
    )
    page.click("#tool-cut")
    V = session.scene.sheet.vertices
    for node in (2, 2 + 5 * 3):
        click_template(page, V[node])
    page.wait_for_function("window.shelljaxEditor.state.cut_preview.length === 4", timeout=10_000)
    blur(page)
    page.keyboard.press("Escape")
    page.wait_for_function("window.shelljaxEditor.state.cut_preview.length === 0", timeout=10_000)
    assert (
        session.cut_preview == [] and page.evaluate("window.shelljaxEditor.waypoints.length") == 0
    )
    # a cut, then Ctrl+Z with the focus nowhere in particular takes it back
    for node in (2, 2 + 5 * 3):
        click_template(page, V[node])
    page.wait_for_function("window.shelljaxEditor.state.cut_preview.length === 4", timeout=10_000)
    page.click("#cut-confirm")
    page.wait_for_function(f"window.shelljaxEditor.state.n_nodes > {len(V)}", timeout=10_000)
    n = session.scene.sheet.n_nodes
    blur(page)
    page.keyboard.press("Control+z")
    page.wait_for_function(f"window.shelljaxEditor.state.n_nodes < {n}", timeout=10_000)
    assert session.history.can_redo and session.scene.sheet.n_nodes == len(V)
    assert not errors, errors


def test_a_border_cut_and_a_self_pin_are_refused_with_a_message(editor):
    page, session, _, _, errors = editor
    show(page, session, sj.Scene.rectangle(nx=4, ny=6))
    before, steps = session.scene, len(session.history)
    page.click("#tool-cut")
    V = session.scene.sheet.vertices
    for node in (0, 4):  # both ends of the bottom edge: the path runs along the border
        click_template(page, V[node])
    page.wait_for_function("window.shelljaxEditor.state.cut_preview.length === 5", timeout=10_000)
    page.click("#cut-confirm")
    page.wait_for_function(
        "document.getElementById('sj-error').textContent.includes('nothing to cut')",
        timeout=10_000,
    )
    assert session.scene is before and len(session.history) == steps  # no undo step
    page.keyboard.press("Escape")
    page.click("#tool-pin")
    click_template(page, (1.0, 1.5))
    click_template(page, (1.0, 1.5))  # the same spot
    page.wait_for_function(
        "document.getElementById('sj-error').textContent.includes('overlap')", timeout=10_000
    )
    assert session.scene.pins == () and "pin 1" in error_text(page)
    assert not errors, errors


def test_errors_number_pins_as_shown_and_a_new_page_shows_no_old_error(editor):
    page, session, _, _, errors = editor
    scene = sj.Scene.rectangle(nx=4, ny=6).add_pin((0.3, 0.6), (1.8, 0.6))
    show(page, session, scene.add_pin((1.07, 1.0), (1.8, 2.6)))
    page.click("#tool-cut")
    V = session.scene.sheet.vertices
    for node in (2, 12):  # up through the second pin's handle 2a
        click_template(page, V[node])
    page.wait_for_function("window.shelljaxEditor.state.cut_preview.length >= 2", timeout=10_000)
    page.click("#cut-confirm")
    page.wait_for_function(
        "document.getElementById('sj-error').textContent.includes('split pin')", timeout=10_000
    )
    text = error_text(page)
    assert "split pin 2" in text and "np." not in text and "pins=" not in text, text
    page.keyboard.press("Escape")
    page.reload()
    page.wait_for_function(
        "window.shelljaxEditor && window.shelljaxEditor.state && window.shelljaxEditor.x !== null",
        timeout=30_000,
    )
    page.wait_for_timeout(500)
    assert error_text(page) == ""
    assert not errors, errors


def test_the_density_slider_reaches_paper(editor):
    from shelljax.designs import PAPER_DENSITY

    page, session, _, _, errors = editor
    show(page, session, sj.Scene.rectangle(nx=4, ny=6))
    page.eval_on_selector(
        "#mat-density",
        "e => { e.value = e.min; e.dispatchEvent(new Event('input'));"
        " e.dispatchEvent(new Event('change')); }",
    )
    page.wait_for_function("window.shelljaxEditor.state.material.density < 0.01", timeout=10_000)
    assert session.scene.material.density <= PAPER_DENSITY
    assert not errors, errors


def test_drags_are_drawn_counted_released_and_made_permanent(editor):
    page, session, _, shots, errors = editor
    scene = sj.Scene.rectangle(nx=4, ny=6)
    for node, z in ((7, 0.3), (12, 0.4), (17, 0.3)):
        scene = scene.drag(node, (*scene.sheet.vertices[node], z), permanent=True)
    scene = scene.drag((1.2, 2.2), (1.2, 2.2, 0.3))  # a surface point, temporary
    show(page, session, scene)
    page.wait_for_function(
        "document.getElementById('sj-drags').textContent.startsWith('4 drags (3 permanent)')",
        timeout=10_000,
    )
    shoot(page, shots, "11-drags")
    # drawn: the squares in the template, the spring lines in 3D
    assert colour_pixels(page, "view2d", (0x88, 0, 0)) > 20
    assert colour_pixels(page, "view3d", (204, 25, 25)) > 10
    page.click("#tool-drag")
    page.mouse.click(*page.evaluate("window.shelljaxEditor.templateScreen([1.2, 2.2])"))
    page.wait_for_function("window.shelljaxEditor.selDrag === 3", timeout=10_000)
    page.click("#drag-hold")
    page.wait_for_function(
        "window.shelljaxEditor.state.drags.every((d) => d.permanent)", timeout=10_000
    )
    assert all(d.permanent for d in session.scene.drags)
    v = session.scene.sheet.vertices[12]
    page.mouse.click(*page.evaluate(f"window.shelljaxEditor.templateScreen({v.tolist()})"))
    page.wait_for_function("window.shelljaxEditor.selDrag === 1", timeout=10_000)
    page.click("#drag-release")
    page.wait_for_function("window.shelljaxEditor.state.drags.length === 3", timeout=10_000)
    assert [d.point for d in session.scene.drags][:2] == [7, 17]
    page.click("#drag-release-all")
    page.wait_for_function("window.shelljaxEditor.state.drags.length === 0", timeout=10_000)
    assert session.scene.drags == () and session.history.can_undo
    assert page.text_content("#sj-drags").startswith("0 drags")
    assert not errors, errors


def test_creases_and_fixed_nodes_are_drawn_in_both_views(editor):
    page, session, _, shots, errors = editor
    scene = sj.Scene.rectangle(nx=4, ny=6)
    hinge_edges = scene.sheet.edges[scene.sheet.hinge_edges]
    for k, (a, b) in enumerate(hinge_edges[:12]):
        scene = scene.crease((int(a), int(b)), 0.4 if k % 2 else -0.4)
    show(page, session, scene.fix([0, 4]))
    shoot(page, shots, "12-creases")
    red, blue = (0xDD, 0x22, 0x22), (0x1F, 0x5F, 0xD6)
    for cid, tol in (
        ("view2d", 40),
        ("view3d", 120),
    ):  # 3D: thin lines, shaded (antialiased on a GPU)
        assert colour_pixels(page, cid, red, tol) > 10, cid  # mountains
        assert colour_pixels(page, cid, blue, tol) > 10, cid  # valleys
    # the fixed nodes: dark blue in both views
    assert colour_pixels(page, "view2d", (0, 0, 0x33)) > 10
    assert colour_pixels(page, "view3d", (0, 0, 64)) > 10
    assert not errors, errors


def test_an_opened_design_is_fitted_in_the_3d_view_even_at_the_same_size(editor):
    # the camera of the design before (zoomed into a corner) must not carry over to the
    # next one opened, though its sheet has the same outline
    page, session, _, _, errors = editor
    show(page, session, sj.Scene.rectangle(nx=4, ny=6))
    page.evaluate(
        "(() => { const c = window.shelljaxEditor.cam; c.center = [5, 5, 5]; c.dist = 0.1;"
        " c.update(); })()"
    )
    show(page, session, sj.Scene.rectangle(nx=4, ny=6).fix([0, 4]))
    page.wait_for_function("window.shelljaxEditor.camFitted === true", timeout=10_000)
    cam = page.evaluate(
        "(() => { const c = window.shelljaxEditor.cam; return [c.center, c.dist]; })()"
    )
    lo, hi = session.scene.sheet.vertices.min(0), session.scene.sheet.vertices.max(0)
    h = (hi - lo).max()
    assert np.linalg.norm(np.array(cam[0][:2]) - (lo + hi) / 2) < 0.5 * h, cam
    assert 0.5 * h < cam[1] < 5 * h, cam
    assert not errors, errors


def test_the_shape_is_saved_and_reopened_as_it_was(editor):
    page, session, root, _, errors = editor
    scene = sj.Scene.rectangle(nx=4, ny=6).drag(3, (1.4, 0.3, 0.5), permanent=True)
    show(page, session, scene)
    for _ in range(600):
        if session.settled:
            break
        page.wait_for_timeout(100)
    page.fill("#file-path", "shaped.json")
    page.click("#save")
    page.wait_for_function(
        "window.shelljaxEditor.state.path.endsWith('shaped.json')", timeout=10_000
    )
    saved = np.array(json.loads((root / "shaped.json").read_text())["state"]["x"])
    assert np.abs(saved[:, 2]).max() > 0.2 and np.abs(saved - session.x).max() < 1e-6
    # the file's shape turned a quarter about the drag target: an equilibrium as well, one
    # a solve from the flat sheet does not reach; reopened, the sheet stays there
    p, c, s_ = np.array([1.4, 0.3, 0.5]), 0.0, 1.0
    rot = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
    turned = p + (saved - p) @ rot.T
    sj.save(scene, root / "shaped.json", state=turned)
    page.click("#load")
    far = int(np.argmax(np.linalg.norm(turned - p, axis=1)))  # the node that moved most
    page.wait_for_function(
        f"(() => {{ const q = window.shelljaxEditor.positions(), t = {turned[far].tolist()};"
        f" return Math.hypot(q[{3 * far}] - t[0], q[{3 * far + 1}] - t[1]) < 0.01; }})()",
        timeout=10_000,
    )
    page.wait_for_timeout(1000)  # it stays: it started at an equilibrium
    x = np.array(page.evaluate("window.shelljaxEditor.positions()")).reshape(-1, 3)
    np.testing.assert_allclose(x, turned, atol=1e-3)
    flat = sj.solve(scene, close=False, check=False, max_step=0.1).x
    assert np.abs(flat - turned).max() > 1.0  # not where a solve from flat goes
    assert not errors, errors


def test_contact_checkboxes_switch_the_scene(editor):
    page, session, _, _, errors = editor
    show(page, session, sj.Scene.rectangle(nx=4, ny=6))
    page.check("#self-contact")
    page.wait_for_function("window.shelljaxEditor.state.self_contact === true", timeout=10_000)
    assert session.scene.self_contact is not None and session.scene.ground is None
    page.uncheck("#self-contact")
    page.wait_for_function("window.shelljaxEditor.state.self_contact === false", timeout=10_000)
    assert session.scene.self_contact is None
    assert not errors, errors


def red_pixels(page, cid) -> int:
    import matplotlib.image as mpimg

    r = page.evaluate(
        "(() => { const e = window.shelljaxEditor; e.dirty = true; return e.renders; })()"
    )
    page.wait_for_function(f"window.shelljaxEditor.renders > {r}", timeout=10_000)
    img = (mpimg.imread(io.BytesIO(page.screenshot()), format="png")[..., :3] * 255).astype(int)
    b = page.locator(f"#{cid}").bounding_box()
    c = img[int(b["y"]) : int(b["y"] + b["height"]), int(b["x"]) : int(b["x"] + b["width"])]
    return int(((c[..., 0] > 110) & (c[..., 1] < 90) & (c[..., 2] < 90)).sum())


def test_stretch_colours_the_3d_sheet(editor):
    page, session, _, shots, errors = editor
    scene = sj.Scene.rectangle(nx=4, ny=6).with_material(lam=0.05, mu=0.05)
    scene = scene.fix([0, 34], [(-0.6, -0.6, 0.0), (2.7, 3.6, 0.0)])  # pulled apart
    show(page, session, scene)
    assert red_pixels(page, "view3d") < 50
    page.check("#show-stretch")
    page.wait_for_function(
        "document.getElementById('sj-status').textContent.includes('stretch up to')",
        timeout=10_000,
    )
    assert session.show_stretch
    page.wait_for_timeout(300)
    shoot(page, shots, "14-stretch")
    assert red_pixels(page, "view3d") > 500
    page.uncheck("#show-stretch")
    page.wait_for_function(
        "!document.getElementById('sj-status').textContent.includes('stretch up to')",
        timeout=10_000,
    )
    assert red_pixels(page, "view3d") < 50
    assert not errors, errors


def test_the_template_downloads_from_the_page_with_its_options(editor):
    page, session, _, _, errors = editor
    show(page, session, sj.Scene.rectangle(nx=4, ny=6))
    page.check("#fold-hints")
    page.check("#glue-tabs")
    page.select_option("#export-format", "pdf")
    href = page.get_attribute("#download-template", "href")
    assert "template.pdf" in href and "fold_hints=1" in href and "glue_tabs=1" in href
    r = page.request.get(page.url.split("?")[0].rstrip("/") + href)
    assert r.status == 200 and r.body().startswith(b"%PDF")
    assert "template.pdf" in r.headers["content-disposition"]
    assert not errors, errors


def test_software_webgl_draws_without_multisampling(editor):
    # the tests' Chromium renders WebGL with SwiftShader (on the CPU): the page finds that
    # and turns antialiasing off, which took half the CPU of a 60x90 drag's renders
    page, session, _, _, errors = editor
    show(page, session, sj.Scene.rectangle(nx=4, ny=6))
    assert "SwiftShader" in page.evaluate("window.shelljaxEditor.glRenderer")
    assert page.evaluate("window.shelljaxEditor.glSoftware") is True
    attrs = page.evaluate(
        "document.getElementById('view3d').getContext('webgl').getContextAttributes()"
    )
    assert attrs["antialias"] is False and attrs["preserveDrawingBuffer"] is True
    # drawn at the canvas' full resolution once the frames pause
    w, cw = page.evaluate(
        "[document.getElementById('view3d').width, document.getElementById('view3d').clientWidth * devicePixelRatio]"
    )
    assert w == round(cw)
    assert not errors, errors


def test_a_lost_webgl_context_is_reported_and_recovered(editor):
    page, session, _, shots, errors = editor
    show(page, session, sj.Scene.rectangle(nx=4, ny=6))
    page.evaluate(
        "window._lose = document.getElementById('view3d').getContext('webgl')"
        ".getExtension('WEBGL_lose_context'); window._lose.loseContext();"
    )
    page.wait_for_function(
        "getComputedStyle(document.getElementById('sj-gl-note')).display === 'block'",
        timeout=10_000,
    )
    assert "lost" in page.text_content("#sj-gl-note")
    page.evaluate("window._lose.restoreContext()")
    page.wait_for_function("window.shelljaxEditor.glRestored >= 1", timeout=10_000)
    assert page.evaluate("getComputedStyle(document.getElementById('sj-gl-note')).display") == (
        "none"
    )
    shoot(page, shots, "13-restored")  # both views hold a picture again
    assert not errors, errors


def test_without_webgl_the_page_says_so_and_the_template_works(editor):
    page, session, _, shots, _ = editor
    show(page, session, sj.Scene.rectangle(nx=4, ny=6))
    p = page.context.browser.new_page(viewport={"width": 1300, "height": 820})
    errors = []
    p.on("pageerror", lambda e: errors.append(str(e)))
    p.add_init_script(
        "const get = HTMLCanvasElement.prototype.getContext;"
        "HTMLCanvasElement.prototype.getContext = function (kind, ...rest) {"
        " return /webgl/.test(kind) ? null : get.call(this, kind, ...rest); };"
    )
    try:
        p.goto(page.url)
        p.wait_for_function(
            "window.shelljaxEditor && window.shelljaxEditor.x !== null", timeout=30_000
        )
        note = p.text_content("#sj-gl-note")
        assert "needs WebGL" in note and p.is_visible("#sj-gl-note"), note
        p.click("#tool-pin")  # the tools still work
        for xy in ((0.4, 2.5), (1.7, 2.5)):
            click_template(p, xy)
        p.wait_for_function("window.shelljaxEditor.state.pins.length === 1", timeout=10_000)
        shoot_2d = colour_pixels(p, "view2d", (0x1F, 0x77, 0xB4))  # pin 1's colour
        assert shoot_2d > 20
        assert not errors, errors
    finally:
        p.close()


def test_the_fold_slider_folds_a_crease_pattern_part_way(editor):
    page, session, _, _, errors = editor
    scene = sj.Scene.rectangle(nx=4, ny=6)
    for k, (a, b) in enumerate(scene.sheet.edges[scene.sheet.hinge_edges][:8]):
        scene = scene.crease((int(a), int(b)), 0.6 if k % 2 else -0.6)
    show(page, session, sj.Scene.rectangle(nx=4, ny=6))
    assert not page.is_visible("#fold-fraction")  # no creases: no slider
    show(page, session, scene)
    page.wait_for_function(
        "document.getElementById('fold-box').style.display !== 'none'", timeout=10_000
    )
    page.eval_on_selector(
        "#fold-fraction",
        "e => { e.value = '0.4'; e.dispatchEvent(new Event('input'));"
        " e.dispatchEvent(new Event('change')); }",
    )
    page.wait_for_function(
        "Math.abs(window.shelljaxEditor.state.fold_fraction - 0.4) < 1e-9", timeout=10_000
    )
    assert page.text_content("#fold-fraction-value") == "0.40"
    got = [c.rest_angle for c in session.scene.creases]
    assert got == [0.4 * c.rest_angle for c in scene.creases]
    assert session.history.can_undo
    assert not errors, errors
