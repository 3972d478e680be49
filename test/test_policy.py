"""The wired GNFactor policy: shapes at both configs, gradients, the PerAct switch, no render."""

import dataclasses

import numpy as np
import pytest
import torch

from gnfactor_ros.model.batch import BatchKey, PolicyObservation, random_batch
from gnfactor_ros.model.config import load_config
from gnfactor_ros.model.policy import GNFactorPolicy

CPU = torch.device('cpu')


@pytest.fixture(scope='module')
def cpu_config():
    return load_config('cpu')


def _observation(config, batch, index=0, step=0):
    return PolicyObservation(grid=batch[BatchKey.GRID][index],
                             lang_tokens=batch[BatchKey.LANG_TOKENS][index],
                             lang_mask=batch[BatchKey.LANG_MASK][index],
                             gripper_open=True, finger_positions=(0.04, 0.04), step=step)


def test_cpu_forward_shapes_and_finite_loss(cpu_config):
    torch.manual_seed(0)
    policy = GNFactorPolicy(cpu_config)
    batch = random_batch(cpu_config, 2, CPU)
    out = policy.encode_and_act(batch[BatchKey.GRID], batch[BatchKey.PROPRIO],
                                batch[BatchKey.LANG_TOKENS], batch[BatchKey.LANG_MASK])
    n = cpu_config.scene.voxel_size
    assert out.volume.shape == (2, cpu_config.encoder.out_channels, n, n, n)
    assert out.q.translation.shape == (2, n, n, n)
    assert out.q.rotation.shape == (2, 3, 72)
    assert out.q.gripper.shape == (2, 2) and out.q.collision.shape == (2, 2)
    loss, logs = policy(batch)
    assert torch.isfinite(loss)
    assert {'loss_action', 'loss_rgb', 'loss_feature', 'psnr', 'acc_translation'} <= set(logs)
    # log(N^3) + 3 log(72) + 2 log(2) is the loss of a uniform guess; an untrained net is close.
    uniform = np.log(n ** 3) + 3 * np.log(72) + 2 * np.log(2)
    assert logs['loss_action'] == pytest.approx(uniform, rel=0.2)


def test_paper_config_full_policy_forward_at_batch_1():
    config = load_config('paper')
    torch.manual_seed(0)
    policy = GNFactorPolicy(config).eval()
    batch = random_batch(config, 1, CPU, num_rays=4)
    prediction = policy.select_action(_observation(config, batch))
    assert prediction.discrete.translation_index.shape == (3,)
    assert np.all((0 <= prediction.discrete.translation_index)
                  & (prediction.discrete.translation_index < 100))
    lo, hi = np.array(config.scene.bounds_min), np.array(config.scene.bounds_max)
    assert np.all((lo <= prediction.position) & (prediction.position <= hi))
    assert prediction.quaternion_xyzw.shape == (4,) and prediction.quaternion_xyzw[3] >= 0
    assert np.linalg.norm(prediction.quaternion_xyzw) == pytest.approx(1.0, abs=1e-6)


def _encoder_grad_norm(policy):
    return sum(p.grad.abs().sum().item() for p in policy.encoder.parameters()
               if p.grad is not None)


def test_action_and_reconstruction_gradients_both_reach_the_encoder(cpu_config):
    torch.manual_seed(0)
    batch = random_batch(cpu_config, 2, CPU)
    only_action = dataclasses.replace(
        cpu_config, loss=dataclasses.replace(cpu_config.loss, lambda_recon=0.0))
    only_recon = dataclasses.replace(
        cpu_config, loss=dataclasses.replace(cpu_config.loss, action_weight=0.0))
    for config in (only_action, only_recon):
        torch.manual_seed(0)
        policy = GNFactorPolicy(config)
        loss, _ = policy(batch)
        loss.backward()
        assert _encoder_grad_norm(policy) > 0, config.loss
        assert policy.encoder.training  # batch norm in training mode during forward()
    # The reconstruction-only loss gives the perceiver nothing: the gradient path is the field.
    assert all(p.grad is None or p.grad.abs().sum() == 0 for p in policy.perceiver.parameters())


def test_neural_field_off_is_the_peract_baseline(cpu_config):
    baseline_config = dataclasses.replace(cpu_config, use_neural_field=False)
    torch.manual_seed(0)
    baseline = GNFactorPolicy(baseline_config)
    gnfactor = GNFactorPolicy(cpu_config)
    assert baseline.renderer is None
    n_base = sum(p.numel() for p in baseline.parameters())
    n_full = sum(p.numel() for p in gnfactor.parameters())
    assert n_full - n_base == sum(p.numel() for p in gnfactor.renderer.parameters()) > 0
    batch = random_batch(cpu_config, 2, CPU)
    for key in BatchKey.RAY_KEYS:
        del batch[key]
    loss, logs = baseline(batch)
    assert torch.isfinite(loss) and 'loss_rgb' not in logs
    with pytest.raises(KeyError, match='ray_origins'):
        gnfactor(batch)


def test_select_action_never_renders_and_counts_steps(cpu_config):
    torch.manual_seed(0)
    policy = GNFactorPolicy(cpu_config).eval()
    calls = []
    policy.renderer.register_forward_pre_hook(lambda *args: calls.append(1))
    batch = random_batch(cpu_config, 1, CPU)
    obs = dataclasses.replace(_observation(cpu_config, batch), step=None)
    policy.reset()
    steps = [policy.select_action(obs).step for _ in range(3)]
    policy.reset()
    assert steps == [0, 1, 2] and policy.select_action(obs).step == 0
    assert calls == []


def test_select_action_rejects_a_grid_of_the_wrong_size(cpu_config):
    policy = GNFactorPolicy(cpu_config).eval()
    batch = random_batch(cpu_config, 1, CPU)
    obs = dataclasses.replace(_observation(cpu_config, batch),
                              grid=torch.zeros(10, 100, 100, 100))
    with pytest.raises(ValueError, match=r'\(10, 100, 100, 100\).*\(10, 40, 40, 40\)'):
        policy.select_action(obs)


def test_official_language_conditioned_field_is_reachable_by_config(cpu_config):
    config = dataclasses.replace(cpu_config, field=dataclasses.replace(
        cpu_config.field, language_dim=cpu_config.perceiver.token_dim))
    torch.manual_seed(0)
    policy = GNFactorPolicy(config)
    assert policy.renderer.field.in_dim == \
        GNFactorPolicy(cpu_config).renderer.field.in_dim + config.perceiver.token_dim
    batch = random_batch(config, 2, CPU)
    out = policy.encode_and_act(batch[BatchKey.GRID], batch[BatchKey.PROPRIO],
                                batch[BatchKey.LANG_TOKENS], batch[BatchKey.LANG_MASK])
    before = policy.render(out.volume, batch).coarse.rgb
    # Only masked-in tokens count: changing a padded token leaves the rendering unchanged,
    # changing a real one changes it.
    padded = dict(batch)
    padded[BatchKey.LANG_TOKENS] = batch[BatchKey.LANG_TOKENS].clone()
    padded[BatchKey.LANG_TOKENS][:, -1] += 5.0
    real = dict(batch)
    real[BatchKey.LANG_TOKENS] = batch[BatchKey.LANG_TOKENS].clone()
    real[BatchKey.LANG_TOKENS][:, 0] += 5.0
    policy.eval()
    with torch.no_grad():
        base = policy.render(out.volume, batch).coarse.rgb
        assert torch.equal(policy.render(out.volume, padded).coarse.rgb, base)
        assert not torch.allclose(policy.render(out.volume, real).coarse.rgb, base)
    assert before.shape == (2, config.render.rays_per_step, 3)


@pytest.mark.parametrize('decode', ['voxel_centre', 'local_mean'])
def test_select_action_picks_only_voxels_the_executor_accepts(cpu_config, decode):
    # The cpu scene's keyframe box is the arm's workspace: its floor (z 0.02 m) is a voxel face.
    scene = cpu_config.scene
    mask = scene.keyframe_voxel_mask()
    lo = np.array(scene.bounds_min) + np.array(scene.resolution) * 0.5
    floor_layer = int(round((scene.keyframe_min[2] - scene.bounds_min[2]) / scene.resolution[2]))
    assert not mask[:, :, :floor_layer].any() and mask[:, :, floor_layer:].any()
    assert lo[2] + scene.resolution[2] * floor_layer >= scene.keyframe_min[2]
    torch.manual_seed(0)
    policy = GNFactorPolicy(cpu_config).eval()
    policy.translation_decode = decode      # local_mean: the offset stays among allowed voxels
    with torch.no_grad():   # all logits equal: an unmasked argmax is voxel (0, 0, 0), off the box
        policy.heads.translation.weight.zero_()
        policy.heads.translation.bias.zero_()
    assert not mask[0, 0, 0]
    batch = random_batch(cpu_config, batch_size=1, device=torch.device('cpu'))
    obs = _observation(cpu_config, batch)
    for _ in range(3):
        prediction = policy.select_action(obs)
        index = prediction.discrete.translation_index
        assert mask[tuple(index)]
        assert np.all(prediction.position >= scene.keyframe_min)
        assert np.all(prediction.position <= scene.keyframe_max)
        assert np.all(prediction.top_voxel_centres[:, 2] >= scene.keyframe_min[2])


def test_scene_keyframe_box_is_validated():
    from gnfactor_ros.core.scene import ConfigError, SceneConfig
    assert SceneConfig().keyframe_voxel_mask().all()                 # no box: every voxel
    with pytest.raises(ConfigError, match='both or neither'):
        SceneConfig(keyframe_min=(0.0, 0.0, 0.0))
    with pytest.raises(ConfigError, match='keyframe box'):
        SceneConfig(keyframe_min=(0.0, 0.0, float('nan')), keyframe_max=(1.0, 1.0, 1.0))


def test_bf16_runs_only_the_encoder_first_block_in_bf16_and_the_rest_in_fp32(cpu_config):
    torch.manual_seed(0)
    policy = GNFactorPolicy(cpu_config).eval()
    obs = _observation(cpu_config, random_batch(cpu_config, 1, CPU))
    dtypes = []
    for module in (policy.encoder.conv0, policy.encoder.conv1, policy.encoder.conv11,
                   policy.encoder.conv_out, policy.perceiver, policy.heads.translation,
                   policy.heads.mlp):
        module.register_forward_hook(lambda module, args, out: dtypes.append(out.dtype))
    fp32 = policy.select_action(obs)
    assert dtypes == [torch.float32] * 7
    dtypes.clear()
    policy.precision = 'bf16'
    bf16 = policy.select_action(obs)
    # conv0 in bf16 (where AMX pays most); the rest of the UNet, the Perceiver and the heads
    # in fp32 (each more bf16 stage flipped more near-ties).
    assert dtypes == [torch.bfloat16] + [torch.float32] * 6
    assert bf16.top_voxel_scores.dtype == np.float32
    # bf16 rounding moves the logits a little: the bf16 choice is among fp32's best voxels.
    best = {tuple(np.round(c, 6)) for c in fp32.top_voxel_centres}
    assert tuple(np.round(bf16.top_voxel_centres[0], 6)) in best
    with pytest.raises(ValueError, match=r"precision='fp16': expected one of \('fp32', 'bf16'\)"):
        policy.precision = 'fp16'
    assert policy.precision == 'bf16'


def test_bf16_path_equals_its_reference_composition_and_stays_close_to_fp32(cpu_config):
    """encode_and_act(precision='bf16') = conv0 under autocast, then the fp32 modules called
    one by one; fp32 stays the exact default (training and select_action alike)."""
    from gnfactor_ros.model.policy import inference_autocast
    torch.manual_seed(0)
    policy = GNFactorPolicy(cpu_config).eval()
    batch = random_batch(cpu_config, 1, CPU)
    inputs = (batch[BatchKey.GRID], batch[BatchKey.PROPRIO], batch[BatchKey.LANG_TOKENS],
              batch[BatchKey.LANG_MASK])
    with torch.no_grad():
        fast = policy.encode_and_act(*inputs, precision='bf16')
        fp32 = policy.encode_and_act(*inputs)
        # The grid and the instruction's filters of it (fp32), then conv0 under autocast.
        encoder_in = policy.encoder_input(inputs[0], inputs[2], inputs[3])  # (1, 10 + K, ...)
        with inference_autocast(CPU, 'bf16'):
            conv0 = policy.encoder.conv0(encoder_in)                       # (1, c0, N, N, N)
        volume = policy.encoder.from_conv0(conv0.float())                  # (1, C_v, N, N, N)
        v_pt = policy.perceiver(volume, *inputs[1:])
        reference = policy.heads(torch.cat([volume, v_pt], dim=1), inputs[1],
                                 voxel_mask=policy.keyframe_mask)
        assert torch.equal(fp32.volume, policy.encoder(encoder_in))        # fp32 untouched
    assert fast.volume.dtype == torch.float32 and torch.equal(fast.volume, volume)
    for name in ('translation', 'rotation', 'gripper', 'collision'):
        ours, ref, exact = (getattr(q, name) for q in (fast.q, reference, fp32.q))
        assert ours.dtype == torch.float32 and torch.equal(ours, ref), name
        # Only conv0's rounding separates it from fp32: a few bf16 steps (2^-8) at most.
        scale = exact.abs().max()
        assert (ours - exact).abs().max() <= 0.02 * scale, name


def test_local_mean_decode_moves_the_keyframe_inside_its_voxel_only(cpu_config):
    torch.manual_seed(0)
    policy = GNFactorPolicy(cpu_config).eval()
    assert policy.translation_decode == 'local_mean'                  # the default
    obs = _observation(cpu_config, random_batch(cpu_config, 1, CPU))
    policy.translation_decode = 'voxel_centre'
    centre = policy.select_action(obs)
    policy.translation_decode = 'local_mean'
    moved = policy.select_action(obs)
    resolution = np.asarray(cpu_config.scene.resolution)
    assert np.array_equal(moved.discrete.translation_index, centre.discrete.translation_index)
    shift = (moved.position - centre.position) / resolution           # voxels, per axis
    assert np.all(np.abs(shift) < 1.0) and np.abs(shift).max() > 1e-4
    np.testing.assert_array_equal(moved.quaternion_xyzw, centre.quaternion_xyzw)
    with pytest.raises(ValueError, match=r"translation_decode='centre'.*local_mean"):
        policy.translation_decode = 'centre'


def test_a_keyframe_whose_gripper_would_enter_the_table_gives_way_to_the_next_best(cpu_config):
    from gnfactor_ros.core.action_coding import DiscreteAction
    from gnfactor_ros.motion.config import load_motion_config
    from gnfactor_ros.motion.gripper_clearance import GripperClearance

    policy = GNFactorPolicy(cpu_config).eval()
    policy.translation_decode = 'voxel_centre'            # local_mean below
    policy.gripper_clearance = GripperClearance.from_motion_config(
        load_motion_config('xarm7')).clearance
    coder, n = policy.action_coder, cpu_config.scene.voxel_size
    # A drawer-handle grip: approach level, fingers opening up and down (Euler x 90 deg, bin
    # 54); the gripper body reaches 5.8 cm + its 1 cm margin below the TCP. The rotation head is
    # sure of it (10 nats over any other bin); the translation puts voxel z 5 (4.25 cm) first,
    # then z 6 (5.75 cm, the body still in the margin), then z 7 (7.25 cm) 1 nat behind; far
    # away, a voxel more likely than z 7 that would clear too, but is not where the policy aims.
    rotation_logits = torch.zeros(1, 3, coder.rotation_bins)
    rotation_logits[0, 0, 54] = rotation_logits[0, 1, 36] = rotation_logits[0, 2, 36] = 10.0
    translation = torch.full((1, n, n, n), -20.0)
    for z, logit in ((5, 5.0), (6, 4.5), (7, 4.0)):
        translation[0, 20, 20, z] = logit
    translation[0, 5, 5, 20] = 4.2
    argmax = DiscreteAction(translation_index=np.array([20, 20, 5]),
                            rotation_index=np.array([54, 36, 36]), gripper_open=1,
                            ignore_collision=0)
    position = coder.decode(argmax).position
    chosen, moved, quaternion, rank, clearance = policy._clear_the_table(
        translation, rotation_logits, argmax, position)
    assert chosen.translation_index.tolist() == [20, 20, 7] and rank == 2       # lifted 2 voxels
    assert chosen.rotation_index.tolist() == [54, 36, 36] and clearance >= 0
    np.testing.assert_allclose(moved, coder.decode(chosen).position)
    np.testing.assert_allclose(quaternion, coder.decode(chosen).quaternion_xyzw)
    assert policy.gripper_clearance(position[None], quaternion[None])[0] < 0    # was refused
    # When turning is the cheaper change (the rotation head torn between two bins), it turns:
    # down (Euler x 180 deg, bin 0) clears at 4.8 cm.
    torn = rotation_logits.clone()
    torn[0, 0, 0] = 9.5
    chosen, moved, _, rank, _ = policy._clear_the_table(translation, torn, argmax, position)
    assert chosen.rotation_index.tolist() == [0, 36, 36] and rank == 1
    assert chosen.translation_index.tolist() == [20, 20, 5]
    np.testing.assert_array_equal(moved, position)
    # High above the table the argmax clears: it is sent as it is.
    high = dataclasses.replace(argmax, translation_index=np.array([20, 20, 30]))
    lifted = translation.clone()
    lifted[0, 20, 20, 30] = 9.0
    same, _, _, rank, clearance = policy._clear_the_table(lifted, rotation_logits, high,
                                                          coder.decode(high).position)
    assert same is high and rank == 0 and clearance > 0
    # local_mean: the argmax is moved inside its voxel, a stand-in goes at its voxel's centre
    # (z 7's own local mean pulls it down towards z 6, back into the margin).
    from gnfactor_ros.model.heads import subvoxel_offset
    policy.translation_decode = 'local_mean'
    resolution = np.asarray(cpu_config.scene.resolution)
    pulled = position + subvoxel_offset(translation, torch.tensor([[20, 20, 5]]))[0].numpy() \
        * resolution
    chosen, moved, quaternion, _, clearance = policy._clear_the_table(
        translation, rotation_logits, argmax, pulled)
    assert chosen.translation_index.tolist() == [20, 20, 7]
    np.testing.assert_allclose(moved, coder.decode(chosen).position)
    assert clearance >= 0 and policy.gripper_clearance(moved[None], quaternion[None])[0] >= 0
    seven_offset = subvoxel_offset(translation, torch.tensor([[20, 20, 7]]))[0].numpy()
    assert seven_offset[2] < -0.1 and policy.gripper_clearance(
        (moved + seven_offset * resolution)[None], quaternion[None])[0] < 0
    policy.translation_decode = 'voxel_centre'
    # When no candidate clears, the argmax goes (and the planner refuses it, naming why).
    policy.gripper_clearance = lambda p, q: np.full(len(p), -0.01)
    kept, _, _, rank, clearance = policy._clear_the_table(translation, rotation_logits, argmax,
                                                          position)
    assert kept is argmax and rank == 0 and clearance == -0.01


def test_select_action_reports_the_clearance_of_what_it_sends(cpu_config):
    from gnfactor_ros.model.heads import rotation_candidates

    torch.manual_seed(0)
    policy = GNFactorPolicy(cpu_config).eval()
    obs = _observation(cpu_config, random_batch(cpu_config, 1, CPU))
    plain = policy.select_action(obs)
    assert plain.candidate_rank == 0 and plain.gripper_clearance_m is None
    seen = []

    def only_the_sixth(positions, quaternions):   # the argmax voxel with rotation 5 clears
        seen.append(len(positions))
        return np.where(np.arange(len(positions)) == 5, 0.01, -0.01)

    policy.gripper_clearance = only_the_sixth
    checked = policy.select_action(obs)
    index = plain.discrete.translation_index                     # 5^3 voxels in the grid x 4^3
    inside = np.prod([min(i + 2, 39) - max(i - 2, 0) + 1 for i in index])
    assert seen == [1, inside * 64]                # the argmax alone first, then the search
    assert checked.candidate_rank >= 5 and checked.gripper_clearance_m == 0.01
    np.testing.assert_array_equal(checked.position, plain.position)
    np.testing.assert_array_equal(checked.discrete.translation_index,
                                  plain.discrete.translation_index)
    with torch.no_grad():
        out = policy.encode_and_act(obs.grid[None], *_proprio_and_tokens(cpu_config, obs))
    indices, _ = rotation_candidates(out.q.rotation, 4)
    assert indices[0, 0].tolist() == plain.discrete.rotation_index.tolist()
    assert indices[0, 5].tolist() == checked.discrete.rotation_index.tolist()


def _proprio_and_tokens(config, obs):
    from gnfactor_ros.model.batch import make_proprio
    proprio = make_proprio(obs.gripper_open, obs.finger_positions, obs.step,
                           config.episode_keyframes)
    return proprio[None], obs.lang_tokens[None], obs.lang_mask[None]
