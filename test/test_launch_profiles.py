"""Launch profiles, the replay scorer and the run summary (no processes here)."""

import numpy as np
import pytest

from gnfactor_ros.core.action_coding import ActionCoder
from gnfactor_ros.launch.profiles import load_profile, PROFILES
from gnfactor_ros.launch.summary import format_summary
from gnfactor_ros.model.config import load_config
from gnfactor_ros.paths import share_dir
from gnfactor_ros.data.demo_steps import demo_episode
from gnfactor_ros.suite.monitor import ReplayScorer, RunBook
from gnfactor_ros.core.params import node_defaults
from gnfactor_ros.data.protocol import KeyframeCommand

BAG = share_dir('bags') / 'push_button_v00_s0000'


@pytest.mark.parametrize('name', PROFILES)
def test_every_profile_loads_and_only_overrides_declared_parameters(name):
    profile = load_profile(name)
    assert profile.nodes
    for node, params in profile.nodes.items():
        unknown = set(params) - set(node_defaults(node))
        assert not unknown, f'{name}: {node} has no parameters {unknown}'


def test_overrides_apply_and_bad_ones_name_the_problem():
    profile = load_profile('replay', ['policy.device=cuda', 'bag_play.rate=2'])
    assert profile.nodes['policy']['device'] == 'cuda' and profile.nodes['bag_play']['rate'] == 2
    with pytest.raises(ValueError, match="node 'planner' is not in profile"):
        load_profile('replay', ['planner.rate=1'])
    with pytest.raises(ValueError, match='expected node.param=value'):
        load_profile('replay', ['policy'])
    with pytest.raises(ValueError, match="launch profile 'moon'"):
        load_profile('moon')


@pytest.mark.parametrize('name, override, match', [
    ('replay', 'policy.top_kk=5',
     r"node policy: PolicyConfig: unknown parameters \['top_kk'\] \(known: .*top_k,"),
    ('sim', 'linear_motion_executor.stale_after_s=.inf', 'stale_after_s=inf: expected a finite'),
    ('sim', 'linear_motion_executor.goal_tolerance_rad=[.nan]',
     r'goal_tolerance_rad=\[nan\]: expected float'),
    ('sim', 'linear_motion_executor.model_config=paper',
     r"model_config differs between voxelizer='cpu', policy='cpu', "
     r"linear_motion_executor='paper'"),
    ('sim', 'policy.motion_config=my_arm',
     r"motion_config differs between policy='my_arm', linear_motion_executor='xarm7'"),
    ('real', 'linear_motion_executor.monitor_hz=0', r'monitor_hz=0.0: expected > 0'),
    ('replay', 'bag_play.rate=fast', r"rate='fast': expected float"),
    ('replay', 'policy.top_k=[1,', r"--set 'policy.top_k=\[1,': value '\[1,' is not valid YAML"),
])
def test_the_merged_parameters_of_every_node_are_checked_before_launch(name, override, match):
    with pytest.raises(ValueError, match=match):
        load_profile(name, [override])


def _answer(demo, step, *, shift=0.0, episode=0):
    target = demo.steps[step]
    return KeyframeCommand(episode, step, target.position + np.array([shift, 0, 0]),
                           target.quaternion_xyzw, target.gripper_open, False, 0)


def test_replay_scorer_requests_each_demo_step_and_scores_answers():
    demo = demo_episode(BAG)
    assert len(demo.steps) == 4 and demo.instruction == 'push the red button'
    scorer = ReplayScorer([demo], ActionCoder(load_config('cpu').scene))
    (first,) = scorer.on_bag_status({'state': 'playing', 'index': 0, 'offset_ns': 1000})
    assert (first.episode, first.step) == (0, 0)
    assert first.observe_after_ns == demo.steps[0].observe_after_ns + 1000
    assert scorer.on_bag_status({'state': 'playing', 'index': 0}) == []   # no repeat
    half = ReplayScorer([demo], ActionCoder(load_config('cpu').scene))
    start = demo.steps[0].observe_after_ns + 1                           # the bag's first stamp
    (slow,) = half.on_bag_status({'state': 'playing', 'index': 0, 'offset_ns': 1000,
                                  'bag_start_ns': start, 'rate': 0.5})
    (later,) = half.on_keyframe(_answer(demo, 0))
    # At half rate the step frame comes twice as long after the start as in the bag.
    assert later.observe_after_ns - slow.observe_after_ns == pytest.approx(
        2 * (demo.steps[1].observe_after_ns - demo.steps[0].observe_after_ns), abs=2)
    (second,) = scorer.on_keyframe(_answer(demo, 0))
    assert second.step == 1 and second.observe_after_ns > first.observe_after_ns
    assert scorer.on_keyframe(_answer(demo, 0, shift=0.5)) == []          # answered already
    assert scorer.on_keyframe(_answer(demo, 1, episode=7)) == []          # another episode
    scorer.on_keyframe(_answer(demo, 1, shift=0.05))
    summary = scorer.summary()
    assert summary['steps_answered'] == 2 and summary['steps_expected'] == 4
    row = summary['all']
    assert row['translation_cm_median'] == pytest.approx(2.5)
    assert row['rotation_accuracy'] == 1.0 and row['gripper_accuracy'] == 1.0


def test_summary_says_plainly_when_the_model_is_untrained():
    book = RunBook('replay')
    book.on_diagnostics({'gnfactor_ros: policy': {
        'untrained': 'true', 'latency.predict.median_ms': '71.5'}})
    book.on_keyframe(KeyframeCommand(0, 0, np.zeros(3), np.array([0, 0, 0, 1.0]), True, False,
                                     1_000_000), 51_000_000)
    summary = book.summary(None)
    assert summary['model'].startswith('UNTRAINED')
    assert summary['end_to_end_ms']['median'] == 50.0
    assert summary['stages_ms'] == {'policy.predict': 71.5}
    text = format_summary(summary)
    assert 'The model is untrained' in text and '| policy.predict | 71.5 |' in text
    trained = RunBook('replay')
    trained.on_diagnostics({'gnfactor_ros: policy': {
        'untrained': 'false', 'checkpoint': 'package://gnfactor_ros/models/cpu/gnfactor.pt'}})
    text = format_summary(trained.summary(None))
    assert 'untrained' not in text
    assert 'model: checkpoint package://gnfactor_ros/models/cpu/gnfactor.pt' in text


def test_msgs_doc_nodes_md_is_current():
    from gnfactor_ros.suite.node_docs import render
    assert (share_dir('msgs_doc') / 'nodes.md').read_text() == render(), (
        'msgs_doc/nodes.md is out of date: python -m gnfactor_ros.suite.node_docs > '
        'msgs_doc/nodes.md')


def test_every_node_declares_exactly_its_yaml_parameters():
    import dataclasses
    from gnfactor_ros.suite.node_docs import config_class, NODE_CONFIGS
    for node in NODE_CONFIGS:
        fields = {f.name for f in dataclasses.fields(config_class(node))}
        assert fields == set(node_defaults(node)), node
        assert all(f.metadata.get('description') for f in dataclasses.fields(
            config_class(node))), f'{node}: a parameter without a description'


def test_the_launch_ros_file_builds_every_profile_from_the_same_yaml():
    """launch/gnfactor.launch.py cannot run here (no launch_ros wheel): check what it uses."""
    import ast
    path = share_dir('launch') / 'gnfactor.launch.py'
    tree = ast.parse(path.read_text())
    functions = {node.name for node in ast.walk(tree) if isinstance(node, ast.FunctionDef)}
    assert 'generate_launch_description' in functions
    imported = {alias.name for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)
                for alias in node.names}
    assert {'load_profile', 'Node', 'OnProcessExit', 'Shutdown'} <= imported
    source = path.read_text()
    assert "executable=node" in source and "share / 'config' / f'{node}.yaml'" in source
