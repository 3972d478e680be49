"""GNFactor: the voxel encoder shared by the Perceiver policy and the neural feature field.

This file only wires the modules (nerfstudio style). `select_action` runs encoder -> Perceiver ->
Q heads and never touches the renderer; `forward` adds the field's reconstruction loss when the
config has `use_neural_field` (False gives the PerAct baseline from the same code).

Precision (select_action only; training is fp32): 'bf16' runs the voxel encoder's first block
(conv0: Conv3d 10 -> c0, BatchNorm, LeakyReLU) under bf16 autocast (AMX on CPUs that have it)
and everything after it in fp32. Why only that block (`gnfactor bench precision`,
bench/RESULTS.md; shipped cpu checkpoints, 744 keyframe steps of 120 demo bags):
- whole-network autocast kept all four fields of only 82-83% of the keyframes: Q_trans and the
  MLP's logits rounded to bf16 (relative steps of 2^-8) tie near the top;
- the whole encoder in bf16, the rest fp32: 97.4-97.7%;
- conv0 alone: 99.1-99.3%; each flip left is a near-tie (fp32 top-2 margin below 0.4% of
  |Q|) or follows one (the 'local' heads read the flipped voxel).
conv0 is also where bf16 pays most: fp32 oneDNN runs this 10-input-channel conv far off its fast
path (about 18x slower than bf16 at 40^3, most of the fp32 forward), while the other blocks gain
2-5x, and the Perceiver, conv_out and the MLP gain nothing or lose to the casts. At the
paper config (100^3) conv0 is a small share of the forward and bf16 is about fp32's speed.
"""

from __future__ import annotations

import contextlib
import dataclasses
from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch
from torch import nn

from gnfactor_ros.core import rotation
from gnfactor_ros.core.action_coding import ActionCoder, DiscreteAction
from gnfactor_ros.model.batch import BatchKey, make_proprio, PolicyObservation
from gnfactor_ros.model.config import GNFactorConfig
from gnfactor_ros.model.field import NeuralFeatureField
from gnfactor_ros.model.heads import (LanguageFiLM, masked_token_mean, QHeads, QOutput,
                                      rotation_candidates, subvoxel_offset, top_voxels,
                                      translation_argmax)
from gnfactor_ros.model.language_query import LanguageVoxelQuery
from gnfactor_ros.model.losses import action_accuracy, action_loss, reconstruction_loss
from gnfactor_ros.model.perceiver import PerceiverIO
from gnfactor_ros.model.rays import Rays
from gnfactor_ros.model.renderer import NeuralRenderer, RenderPasses
from gnfactor_ros.model.unet3d import VoxelEncoder

# Inference precisions: fp32, or the encoder's first block in bf16 (module docstring).
PRECISIONS = ('fp32', 'bf16')
# Where select_action puts the keyframe inside its translation voxel: the voxel's centre
# (PerAct), or the centre moved by the Q distribution's local mean (heads.subvoxel_offset).
TRANSLATION_DECODES = ('voxel_centre', 'local_mean')
# With a gripper clearance check set, the keyframes select_action may send instead of an argmax
# whose gripper would enter the table: the voxels near it x the best 4 bins of each rotation axis.
# Every voxel within 2 of the argmax (per axis, 5^3) may stand in for it: a fallback keyframe next
# to the one the policy wants (lifted, most often), never one elsewhere in the scene that
# happens to clear.
CANDIDATE_REACH_VOXELS = 2
ROTATION_CANDIDATES_PER_AXIS = 4
# The clearance check: TCP positions (K, 3) and quaternions (K, 4) -> (K,) metres, < 0 refused
# (motion.gripper_clearance.GripperClearance.clearance).
ClearanceCheck = Callable[[np.ndarray, np.ndarray], np.ndarray]


def inference_autocast(device: torch.device, precision: str) -> contextlib.AbstractContextManager:
    """The context the bf16 stages run in: none for fp32, torch.autocast(bfloat16) for bf16."""
    if precision not in PRECISIONS:
        raise ValueError(f'precision={precision!r}: expected one of {PRECISIONS}')
    if precision == 'fp32':
        return contextlib.nullcontext()
    return torch.autocast(device_type=device.type, dtype=torch.bfloat16)


@dataclass(frozen=True)
class PolicyOutput:
    """One network pass: the Q values and the shared volume they came from."""

    q: QOutput
    volume: torch.Tensor                  # (B, C_v, N, N, N) the representation v


@dataclass(frozen=True)
class PredictedKeyframe:
    """A decoded keyframe action in the robot base frame."""

    position: np.ndarray                  # (3,) metres: the voxel's centre, or moved (local_mean)
    quaternion_xyzw: np.ndarray           # (4,) w >= 0
    gripper_open: bool
    ignore_collision: bool
    discrete: DiscreteAction
    step: int                             # the keyframe step this prediction belongs to
    top_voxel_centres: np.ndarray         # (k, 3) centres of the best translation voxels
    top_voxel_scores: np.ndarray          # (k,) their softmax probabilities
    candidate_rank: int = 0               # candidates more likely than the one sent (0: argmax)
    gripper_clearance_m: float | None = None   # of the sent pose, when a check is set


class GNFactorPolicy(nn.Module):
    """Encoder + Perceiver IO + Q heads, with the neural feature field for training."""

    def __init__(self, config: GNFactorConfig) -> None:
        super().__init__()
        self.config = config
        scene = config.scene
        queries = config.encoder.language_query_channels
        self.encoder = VoxelEncoder(config.encoder, in_channels=scene.grid_channels + queries)
        volume_channels = config.encoder.out_channels
        self.perceiver = PerceiverIO(config.perceiver, volume_channels=volume_channels,
                                     voxel_size=scene.voxel_size)
        self.heads = QHeads(config.heads,
                            in_channels=volume_channels + config.perceiver.out_channels,
                            proprio_dim=config.perceiver.proprio_dim)
        self.language_film = (LanguageFiLM(config.perceiver.lang_dim, self.heads.in_channels,
                                           whitened=config.heads.film_input == 'whitened')
                              if config.heads.language_film else None)
        # The instruction code both read: the FiLM's input (mean token [+ whitened]).
        code_dim = config.perceiver.lang_dim * (2 if self.needs_instruction_statistics else 1)
        self.language_query = (LanguageVoxelQuery(scene.grid_channels, code_dim, queries,
                                                  config.encoder.leaky_relu_slope)
                               if queries else None)
        self.renderer: NeuralRenderer | None = None
        if config.use_neural_field:
            field = NeuralFeatureField(config.field, volume_channels=volume_channels)
            self.renderer = NeuralRenderer(field=field, config=config.render)
            if config.loss.standardize_features:
                # The training set's per-channel teacher statistics (set_feature_statistics);
                # they travel in the checkpoint so a render can be mapped back to the teacher's.
                features = config.field.feature_dim
                self.register_buffer('feature_mean', torch.zeros(features))
                self.register_buffer('feature_std', torch.ones(features))
        # Voxels a keyframe may be sent to (scene.keyframe_min/max); rebuilt from the config,
        # so not in the state dict.
        self.register_buffer('keyframe_mask', torch.from_numpy(scene.keyframe_voxel_mask()),
                             persistent=False)
        # Set by the trainer on logging steps: forward() then also measures the field's share of
        # the gradient reaching the volume v (two extra partial backward passes).
        self.measure_field_share = False
        self.register_buffer('bounds_min', torch.tensor(scene.bounds_min, dtype=torch.float32))
        self.register_buffer('bounds_max', torch.tensor(scene.bounds_max, dtype=torch.float32))
        self.action_coder = ActionCoder(scene, rotation_bins=config.heads.rotation_bins)
        self._step = 0
        self._precision = 'fp32'
        self._translation_decode = 'local_mean'   # bench/RESULTS.md: +2.4-2.6 points closed loop
        # None: send the argmax rotation as it is (training, offline metrics); a check: the most
        # likely rotation whose gripper clears the table (select_action).
        self.gripper_clearance: ClearanceCheck | None = None

    @property
    def precision(self) -> str:
        """select_action's network precision, one of PRECISIONS (training ignores it)."""
        return self._precision

    @precision.setter
    def precision(self, value: str) -> None:
        if value not in PRECISIONS:
            raise ValueError(f'precision={value!r}: expected one of {PRECISIONS}')
        self._precision = value

    @property
    def translation_decode(self) -> str:
        """select_action's position inside the chosen voxel, one of TRANSLATION_DECODES."""
        return self._translation_decode

    @translation_decode.setter
    def translation_decode(self, value: str) -> None:
        if value not in TRANSLATION_DECODES:
            raise ValueError(f'translation_decode={value!r}: expected one of '
                             f'{TRANSLATION_DECODES}')
        self._translation_decode = value

    @property
    def device(self) -> torch.device:
        return self.bounds_min.device

    def reset(self) -> None:
        """Start a new episode: the proprioception time channel restarts at step 0."""
        self._step = 0

    def encode_and_act(self, grid: torch.Tensor, proprio: torch.Tensor,
                       lang_tokens: torch.Tensor, lang_mask: torch.Tensor | None,
                       target_index: torch.Tensor | None = None, *,
                       precision: str = 'fp32') -> PolicyOutput:
        """grid (B, 10, N, N, N), proprio (B, 4), lang (B, L, D) -> Q values and the volume v.

        target_index (B, 3): the voxel 'local' heads read (training: the label's); None: the
        argmax of Q_trans among the voxels a keyframe may be sent to. precision: one of
        PRECISIONS; 'bf16' runs only the encoder's first block in bf16, the outputs are fp32.
        """
        volume = self.encode(grid, lang_tokens, lang_mask, precision=precision)
        v_pt = self.perceiver(volume, proprio, lang_tokens, lang_mask)     # (B, C_pt, N, N, N)
        # The skip connection: (v, v_PT) side by side, (B, C_v + C_pt, X, Y, Z).
        if self.language_film is not None:
            fused = self.language_film((volume, v_pt), lang_tokens, lang_mask)
        else:
            fused = torch.cat([volume, v_pt], dim=1)
        q = self.heads(fused, proprio, target_index=target_index, voxel_mask=self.keyframe_mask)
        return PolicyOutput(q=q, volume=volume)

    def instruction_code(self, lang_tokens: torch.Tensor,
                         lang_mask: torch.Tensor | None) -> torch.Tensor:
        """lang (B, L, D) -> the FiLM's input: the mean token (B, D), or with its whitened
        copy (B, 2 D) (heads.film_input whitened)."""
        pooled = masked_token_mean(lang_tokens.float(), lang_mask)          # (B, D)
        return pooled if self.language_film is None else self.language_film.film_input(pooled)

    def encoder_input(self, grid: torch.Tensor, lang_tokens: torch.Tensor,
                      lang_mask: torch.Tensor | None) -> torch.Tensor:
        """grid (B, 10, N, N, N) -> the UNet's input: the grid, with the instruction's query
        channels after it when encoder.language_query_channels > 0: (B, 10 + K, N, N, N)."""
        if self.language_query is None:
            return grid
        query = self.language_query(grid, self.instruction_code(lang_tokens, lang_mask))
        return torch.cat([grid, query.to(grid.dtype)], dim=1)              # (B, 10 + K, ...)

    def encode(self, grid: torch.Tensor, lang_tokens: torch.Tensor,
               lang_mask: torch.Tensor | None, *, precision: str = 'fp32') -> torch.Tensor:
        """grid (B, 10, N, N, N), lang (B, L, D) -> the volume v (B, C_v, N, N, N), fp32.

        'bf16' runs only the encoder's first block in bf16 (module docstring)."""
        if precision not in PRECISIONS:
            raise ValueError(f'precision={precision!r}: expected one of {PRECISIONS}')
        encoder_in = self.encoder_input(grid, lang_tokens, lang_mask)
        if precision == 'fp32':
            return self.encoder(encoder_in)                                 # (B, C_v, N, N, N)
        with inference_autocast(grid.device, precision):
            conv0 = self.encoder.conv0_features(encoder_in)                 # (B, c0, N, N, N)
        # fp32 from here: more bf16 flips near-ties (module docstring).
        return self.encoder.from_conv0(conv0.float())                       # (B, C_v, N, N, N)

    @torch.no_grad()
    def set_feature_statistics(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        """Per-channel teacher feature mean and std (F,) the field's targets are scaled by."""
        if not hasattr(self, 'feature_mean'):
            raise RuntimeError('set_feature_statistics needs a field with '
                               'loss.standardize_features')
        features = self.feature_mean.shape[0]
        if mean.shape != (features,) or std.shape != (features,) or not (std > 0).all():
            raise ValueError(f'feature statistics mean {tuple(mean.shape)}, std '
                             f'{tuple(std.shape)}: expected ({features},) each with std > 0')
        self.feature_mean.copy_(mean)
        self.feature_std.copy_(std)

    @property
    def needs_instruction_statistics(self) -> bool:
        """True when the FiLM reads whitened instructions (heads.film_input whitened)."""
        return self.language_film is not None and self.language_film.whitened

    def set_instruction_statistics(self, lang_tokens: torch.Tensor,
                                   lang_mask: torch.Tensor | None) -> int:
        """The distinct training instructions' tokens (I, L, D) and mask (I, L): sets the FiLM's
        whitening (LanguageFiLM.set_instruction_statistics); returns the directions kept."""
        if not self.needs_instruction_statistics:
            raise RuntimeError('set_instruction_statistics needs heads.language_film with '
                               'heads.film_input whitened')
        return self.language_film.set_instruction_statistics(
            masked_token_mean(lang_tokens.float(), lang_mask))

    def _feature_targets(self, features: torch.Tensor) -> torch.Tensor:
        """Teacher features (B, R, F) as the field is trained on them (standardized or raw)."""
        if not hasattr(self, 'feature_mean'):
            return features
        return (features - self.feature_mean) / self.feature_std

    def field_language(self, lang_tokens: torch.Tensor,
                       lang_mask: torch.Tensor | None) -> torch.Tensor | None:
        """The official code's language input to the field, or None for the paper's field.

        The Perceiver's projected instruction tokens, averaged over the real tokens. # (B, D)
        """
        if self.config.field.language_dim == 0:
            return None
        return masked_token_mean(self.perceiver.lang_proj(lang_tokens), lang_mask)  # (B, D)

    def render(self, volume: torch.Tensor, batch: dict[str, torch.Tensor]) -> RenderPasses:
        """Render the batch's target rays from the volume (training only)."""
        if self.renderer is None:
            raise RuntimeError('render() called on a policy built with use_neural_field=False')
        rays = Rays(origins=batch[BatchKey.RAY_ORIGINS], directions=batch[BatchKey.RAY_DIRECTIONS],
                    z_scale=torch.ones_like(batch[BatchKey.RAY_ORIGINS][..., 0]))
        language = self.field_language(batch[BatchKey.LANG_TOKENS], batch.get(BatchKey.LANG_MASK))
        return self.renderer(volume, rays, self.bounds_min, self.bounds_max,
                             sensor_depth=batch.get(BatchKey.RAY_DEPTH), language=language)

    def forward(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        """Joint training loss and loggable floats (lerobot's policy contract)."""
        missing = [k for k in (BatchKey.GRID, BatchKey.PROPRIO, BatchKey.LANG_TOKENS,
                               *BatchKey.ACTION_KEYS) if k not in batch]
        if self.renderer is not None:
            missing += [k for k in BatchKey.RAY_KEYS if k not in batch]
        if missing:
            raise KeyError(f'training batch lacks {missing}; it has {sorted(batch)}')
        out = self.encode_and_act(batch[BatchKey.GRID], batch[BatchKey.PROPRIO],
                                  batch[BatchKey.LANG_TOKENS], batch.get(BatchKey.LANG_MASK),
                                  target_index=batch[BatchKey.TRANSLATION_INDEX])
        targets = [batch[k] for k in BatchKey.ACTION_KEYS]
        loss_cfg = self.config.loss
        act = action_loss(out.q, *targets, translation_sigma=loss_cfg.translation_label_sigma,
                          rotation_sigma=loss_cfg.rotation_label_sigma)
        action_term = loss_cfg.action_weight * act.total
        loss = action_term
        logs = {'loss_translation': act.translation.item(), 'loss_rotation': act.rotation.item(),
                'loss_gripper': act.gripper.item(), 'loss_collision': act.collision.item(),
                'loss_action': act.total.item(), **action_accuracy(out.q, *targets)}
        if self.renderer is not None:
            passes = self.render(out.volume, batch)
            recon = reconstruction_loss(passes, batch[BatchKey.RAY_RGB],
                                        self._feature_targets(batch[BatchKey.RAY_FEATURE]),
                                        valid=batch.get(BatchKey.RAY_VALID))
            recon_total = recon.total(loss_cfg.lambda_feat)
            recon_term = loss_cfg.lambda_recon * recon_total
            loss = loss + recon_term
            logs.update({'loss_rgb': recon.rgb.item(), 'loss_feature': recon.feature.item(),
                         'loss_recon': recon_total.item(), 'psnr': recon.psnr.item()})
            valid = batch.get(BatchKey.RAY_VALID)
            if valid is not None:
                logs['ray_valid_fraction'] = float(valid.float().mean())
            if self.measure_field_share and torch.is_grad_enabled():
                # A batch of demo-augmented frames only (no views) has no field gradient to
                # measure: NaN, not a 0 that would drag the logged share down.
                logs['field_grad_share'] = field_gradient_share(
                    action_term, recon_term, out.volume) \
                    if valid is None or bool(valid.sum() > 0) else float('nan')
        logs['loss'] = loss.item()
        return loss, logs

    @torch.no_grad()
    def select_action(self, obs: PolicyObservation, *, top_k: int = 10) -> PredictedKeyframe:
        """Predict the next keyframe from one observation. Never renders."""
        n = self.config.scene.voxel_size
        if obs.grid.shape != (self.config.scene.grid_channels, n, n, n):
            raise ValueError(f'observation grid shape {tuple(obs.grid.shape)}: expected '
                             f'({self.config.scene.grid_channels}, {n}, {n}, {n})')
        step = obs.step if obs.step is not None else self._step
        proprio = make_proprio(obs.gripper_open, obs.finger_positions, step,
                               self.config.episode_keyframes)
        out = self.encode_and_act(obs.grid[None].to(self.device), proprio[None].to(self.device),
                                  obs.lang_tokens[None].to(self.device),
                                  obs.lang_mask[None].to(self.device), precision=self.precision)
        # Decoding (argmax, softmax, masking) in fp32, also under a caller's own autocast.
        q = QOutput(*(logits.float() for logits in (out.q.translation, out.q.rotation,
                                                    out.q.gripper, out.q.collision)))
        # Only voxels a keyframe may be sent to compete (the heads read the same argmax).
        translation = q.translation.masked_fill(~self.keyframe_mask, float('-inf'))
        index = translation_argmax(translation)                             # (1, 3)
        discrete = DiscreteAction(
            translation_index=index[0].cpu().numpy(),
            rotation_index=q.rotation.argmax(dim=2)[0].cpu().numpy(),
            gripper_open=int(q.gripper.argmax(dim=1)[0]),
            ignore_collision=int(q.collision.argmax(dim=1)[0]))
        action = self.action_coder.decode(discrete)
        position = action.position
        if self.translation_decode == 'local_mean':
            offset = subvoxel_offset(translation, index)[0].cpu().numpy()   # (3,) voxels
            position = position + offset * np.asarray(self.config.scene.resolution)
        quaternion, rank, clearance = action.quaternion_xyzw, 0, None
        if self.gripper_clearance is not None:
            discrete, position, quaternion, rank, clearance = self._clear_the_table(
                translation, q.rotation, discrete, position)
        probabilities = torch.softmax(translation.flatten(1), dim=1)        # (1, N^3)
        best = top_voxels(probabilities.reshape(translation.shape), top_k)
        resolution = np.asarray(self.config.scene.resolution)
        centres = np.asarray(self.config.scene.bounds_min) + resolution * (
            best.indices[0].cpu().numpy() + 0.5)                         # (k, 3)
        self._step = step + 1
        return PredictedKeyframe(position=position, quaternion_xyzw=quaternion,
                                 gripper_open=action.gripper_open,
                                 ignore_collision=action.ignore_collision, discrete=discrete,
                                 step=step, top_voxel_centres=centres,
                                 top_voxel_scores=best.values[0].cpu().numpy(),
                                 candidate_rank=rank, gripper_clearance_m=clearance)

    def _clear_the_table(self, translation: torch.Tensor, rotation_logits: torch.Tensor,
                         discrete: DiscreteAction, position: np.ndarray
                         ) -> tuple[DiscreteAction, np.ndarray, np.ndarray, int, float]:
        """The most likely keyframe whose gripper clears the table, as (discrete action,
        position (3,), quaternion (4,), its rank, its clearance); the argmax keyframe (rank 0)
        when it clears, or when no candidate does (the planner then refuses it, as without a
        check). Why: a refused keyframe leaves the scene as it was, so the argmax would come
        back, and be refused, at every remaining step.

        translation (1, X, Y, Z) masked logits, rotation_logits (1, 3, bins). Candidates: every
        voxel within CANDIDATE_REACH_VOXELS of the argmax that the mask allows x the best
        ROTATION_CANDIDATES_PER_AXIS ** 3 rotations, ranked by joint log-probability (the
        heads are independent softmaxes). The 'local' rotation head read the argmax voxel; its
        rotations stand for the neighbours'.
        """
        quaternion = self.action_coder.decode(discrete).quaternion_xyzw
        clearance = float(self.gripper_clearance(position[None], quaternion[None])[0])
        if clearance >= 0.0:                               # nearly always: nothing to search
            return discrete, position, quaternion, 0, clearance
        rot_index, rot_log_p = rotation_candidates(rotation_logits, ROTATION_CANDIDATES_PER_AXIS)
        rot_index, rot_log_p = rot_index[0].cpu().numpy(), rot_log_p[0].cpu().numpy()  # (R, 3)
        euler = rot_index * self.action_coder.rotation_resolution - 180.0   # (R, 3) degrees
        quaternions = rotation.euler_xyz_to_quaternion(euler, degrees=True)  # (R, 4)
        centre = torch.as_tensor(discrete.translation_index, device=translation.device)
        steps = torch.arange(-CANDIDATE_REACH_VOXELS, CANDIDATE_REACH_VOXELS + 1,
                             device=translation.device)
        cube = torch.stack(torch.meshgrid(steps, steps, steps, indexing='ij'), -1).reshape(-1, 3)
        voxels = centre + cube                                              # (T, 3)
        inside = ((voxels >= 0) & (voxels < torch.tensor(translation.shape[1:],
                                                         device=voxels.device))).all(dim=1)
        voxels = voxels[inside]
        logits = translation[0, voxels[:, 0], voxels[:, 1], voxels[:, 2]]   # (T,)
        # The argmax first (its position is the one decoded), then the rest, best first.
        first = logits.clone()
        first[(voxels == centre).all(dim=1)] = float('inf')
        order = first.argsort(descending=True, stable=True)
        voxels = voxels[order]
        log_p = (logits[order] - torch.logsumexp(translation.flatten(), 0)).cpu().numpy()
        resolution = np.asarray(self.config.scene.resolution)
        positions = np.asarray(self.config.scene.bounds_min) + resolution * (
            voxels.cpu().numpy() + 0.5)                                     # (T, 3)
        # The argmax as decoded (local_mean included); a stand-in at its voxel's centre: the
        # local mean would pull it back towards the mass it stands in for, into the table.
        positions[0] = position
        t, r = len(positions), len(quaternions)
        clearances = np.asarray(self.gripper_clearance(
            np.repeat(positions, r, axis=0), np.tile(quaternions, (t, 1))),
            dtype=np.float64).reshape(t, r)
        score = log_p[:, None] + rot_log_p[None, :]                         # (T, R)
        allowed = (clearances >= 0.0) & np.isfinite(score)
        if not allowed.any():
            return discrete, position, quaternion, 0, clearance
        pick = np.unravel_index(int(np.argmax(np.where(allowed, score, -np.inf))), score.shape)
        rank = int((score > score[pick]).sum())            # better candidates passed over
        chosen = dataclasses.replace(discrete,
                                     translation_index=voxels[pick[0]].cpu().numpy(),
                                     rotation_index=rot_index[pick[1]].copy())
        return chosen, positions[pick[0]], quaternions[pick[1]], rank, \
            float(clearances[pick])


def field_gradient_share(action_term: torch.Tensor, recon_term: torch.Tensor,
                         volume: torch.Tensor) -> float:
    """||dL_recon/dv|| / (||dL_action/dv|| + ||dL_recon/dv||): the field's share of the
    gradient the two objectives send into the shared volume v (the encoder's output)."""
    action_grad, = torch.autograd.grad(action_term, volume, retain_graph=True)
    recon_grad, = torch.autograd.grad(recon_term, volume, retain_graph=True)
    a, r = float(action_grad.norm()), float(recon_grad.norm())
    return r / (a + r) if a + r > 0 else 0.0
