"""`gnfactor bench sim`: the simulated cell's speed, each case next to a same-run reference.

- render time per view (front RGB + depth) at 128x128 and 640x480, vs the same view with
  MuJoCo's default shadows on (REFERENCE 8: shadows dominate CPU rendering);
- physics steps per second of the cell (kinematic arm drive, finger servo, task hooks) vs a bare
  mj_step of the same model and state;
- demo recording throughput (episodes per minute) with the default camera set (front RGB-D,
  left and right at 10 Hz, 19 orbit views and segmentation at rest frames, zstd mcap), vs the
  same expert episode unrecorded (physics and planning only).
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

from gnfactor_ros.bench.timing import BenchSettings, measure, Row

if TYPE_CHECKING:                    # the cell (MuJoCo) loads only when the bench runs
    from gnfactor_ros.sim.cell import SimCell

TASK = 'push_button'


def _render_rows(settings: BenchSettings, cell: SimCell) -> list[Row]:
    from gnfactor_ros.sim.gl import BACKEND
    from gnfactor_ros.sim.render import CellRenderer
    sizes = ((64, 48),) if settings.quick else ((128, 128), (640, 480))
    rows = []
    for width, height in sizes:
        rig = cell.rig.resized(width, height)
        timings = {}
        for shadows in (False, True):
            model = cell.scene.model
            saved = model.vis.quality.shadowsize, model.light_castshadow.copy()
            model.vis.quality.shadowsize = 4096 if shadows else 0
            model.light_castshadow[:] = shadows
            renderer = CellRenderer(cell.scene, rig)
            try:
                timings[shadows] = measure(
                    lambda: renderer.render(cell.physics.data, rig.policy, depth=True),
                    repeats=settings.repeats * 4)
            finally:
                renderer.close()
                model.vis.quality.shadowsize, model.light_castshadow[:] = saved
        rows.append(Row('sim', f'render front RGB + depth {width}x{height} ({BACKEND})',
                        timings[False], 'shadows on (MuJoCo default)', timings[True],
                        'per view; shadows off is the cell default'))
    return rows


def _physics_row(settings: BenchSettings, cell: SimCell) -> Row:
    from gnfactor_ros.sim.gl import mujoco
    steps = 50 if settings.quick else 500
    physics = cell.physics
    model, data = physics.model, physics.data

    def cell_steps() -> None:
        physics.run_to_tick(physics.camera_tick + steps // physics.camera_every)

    def bare_steps() -> None:
        for _ in range(steps // physics.camera_every * physics.camera_every):
            mujoco.mj_step(model, data)
    ours = measure(cell_steps, repeats=settings.repeats)
    bare = measure(bare_steps, repeats=settings.repeats)
    count = steps // physics.camera_every * physics.camera_every
    rate = count / ours.median_s
    realtime = rate * model.opt.timestep
    return Row('sim', f'physics, {count} steps of {model.opt.timestep * 1e3:.0f} ms ({TASK})',
               ours, 'bare mj_step', bare,
               f'{rate:,.0f} steps/s = {realtime:.0f}x real time')


def _recording_row(settings: BenchSettings, cell: SimCell) -> Row:
    from gnfactor_ros.sim.demos import run_expert_episode
    folder = Path(tempfile.mkdtemp(prefix='gnfactor_bench_sim_'))
    counter = iter(range(1000))
    orbit = not settings.quick

    def recorded() -> None:
        run_expert_episode(cell, TASK, 0, 0, bag=folder / f'ep{next(counter)}', orbit=orbit)

    def unrecorded() -> None:
        run_expert_episode(cell, TASK, 0, 0)
    try:
        repeats = 1 if settings.quick else settings.slow_repeats
        with_bag = measure(recorded, repeats=repeats, warmup=0)
        without = measure(unrecorded, repeats=repeats, warmup=0)
        size = sum(f.stat().st_size for f in (folder / 'ep0').iterdir()) / 1e6
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    cameras = 'front RGB-D, left, right' + (', 19 orbit views' if orbit else '')
    return Row('sim', f'record one {TASK} demo ({cameras})', with_bag,
               'the same episode unrecorded', without,
               f'{60.0 / with_bag.median_s:.1f} episodes/min recorded, '
               f'{60.0 / without.median_s:.1f} unrecorded; {size:.1f} MB per bag')


def bench_sim(settings: BenchSettings) -> list[Row]:
    """Render, physics and recording rows (the simulator is imported here, not at start-up)."""
    from gnfactor_ros.sim.cell import SimCell
    cell = SimCell(render='none')
    try:
        cell.reset(TASK, 0, 0)
        rows = _render_rows(settings, cell)
        rows.append(_physics_row(settings, cell))
        rows.append(_recording_row(settings, cell))
    finally:
        cell.close()
    return rows
