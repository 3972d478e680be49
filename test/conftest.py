"""The rigs several test files share: one planner, one language encoder, headless cells, and a
private DDS domain per test.

Session-scoped where the object is stateless for its users (the planner plans from the joints it
is given; the encoder is a pure function of the text), so the Pinocchio model and MiniLM load
once per run instead of once per file. A file that needs another variant (a cell that renders)
defines its own fixture of the same name, which pytest prefers to this one.
"""

from __future__ import annotations

import pytest

from ros_probe import private_domain_id


@pytest.fixture(scope='session')
def planner():
    """The xArm7 linear-motion planner of config/xarm7.yaml (Pinocchio IK + Ruckig)."""
    from gnfactor_ros.motion.config import load_motion_config
    from gnfactor_ros.motion.planner import LinearMotionPlanner
    return LinearMotionPlanner(load_motion_config())


@pytest.fixture(scope='session')
def language():
    """The MiniLM instruction encoder the cpu policy uses (its weights ship in a PyPI wheel)."""
    from gnfactor_ros.foundation import build_language_encoder, LanguageEncoderConfig
    return build_language_encoder(LanguageEncoderConfig(backend='minilm', device='cpu'))


@pytest.fixture(scope='module')
def cell():
    """A MuJoCo cell without cameras (render 'none'): physics, tasks and experts only."""
    from gnfactor_ros.sim.cell import SimCell
    cell = SimCell(render='none')
    yield cell
    cell.close()


@pytest.fixture
def dds_domain(tmp_path, monkeypatch) -> int:
    """A DDS domain of this test's own (its nodes and probe), logs under tmp_path; the
    environment is restored afterwards."""
    domain = private_domain_id()
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain))
    monkeypatch.setenv('ROS_LOG_DIR', str(tmp_path))
    return domain
