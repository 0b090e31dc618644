"""Issue 25: the page draws the plant's field from ``hello.task`` alone (web/renderer.js):
a wider pad and other walls and ceiling in ``PlantParams`` are what the canvas shows."""

from __future__ import annotations

import pytest
from web_flow import module_page

from core.plant import PlanarQuadrotor, PlantParams
from studies import plan

pytestmark = [pytest.mark.browser]

PAD = (233, 237, 242)  # the renderer's pad colour #e9edf2

# Draw an empty field of `task` on a 600 x 450 canvas; the colour at world points (px, y up),
# mapped by hand: the field [x_lo, x_hi] x [y_lo, y_hi] scaled into the canvas, centred.
DRAW_JS = """([task, points]) => import('/static/renderer.js').then((ren) => {
    const c = document.createElement('canvas');
    c.style.width = '600px'; c.style.height = '450px'; document.body.append(c);
    const R = new ren.Renderer(c);
    R.setField(task);
    R.draw(1000);
    const [[xl, xh], [yl, yh]] = [task.x_bounds, task.y_bounds];
    const s = Math.min(c.width / (xh - xl), c.height / (yh - yl));
    const ox = (c.width - (xh - xl) * s) / 2, oy = (c.height - (yh - yl) * s) / 2;
    const one = document.createElement('canvas');  // read through a 1-pixel copy, as test_feedback does
    one.width = one.height = 1;
    const ctx = one.getContext('2d', {willReadFrequently: true});
    const out = points.map(([wx, wy]) => {
        ctx.drawImage(c, Math.round(ox + (wx - xl) * s), Math.round(oy + (yh - wy) * s), 1, 1, 0, 0, 1, 1);
        return Array.from(ctx.getImageData(0, 0, 1, 1).data.slice(0, 3));
    });
    c.remove();
    return out;
})"""


def near(rgb, ref, tol=16) -> bool:
    return all(abs(a - b) <= tol for a, b in zip(rgb, ref))


def test_the_canvas_shows_the_plants_pad(live_server, probe):
    module_page(probe, live_server)
    wide = PlantParams(x_bounds=(-700.0, 650.0), y_bounds=(0.0, 900.0), pad_half_width=150.0)
    probe_points = [[120.0, 6.0], [-120.0, 6.0]]  # inside a 150 px pad, outside the default 64 px one
    for params, on_pad in ((PlantParams(), False), (wide, True)):
        task = plan.task_description(PlanarQuadrotor(params), plan.default_protocol())
        colours = probe.page.evaluate(DRAW_JS, [task, probe_points])
        assert [near(c, PAD) for c in colours] == [on_pad, on_pad], (params, colours)
    # The premise: the pad's centre is pad-coloured with either plant (the mapping is right).
    assert near(probe.page.evaluate(DRAW_JS, [task, [[30.0, 6.0]]])[0], PAD)
