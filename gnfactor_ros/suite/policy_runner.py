"""The policy node's logic: voxel grid + gripper state + instruction -> a keyframe.

Start-up loads the GNFactorPolicy of `checkpoint` (its scene must equal `model_config`'s, the
voxelizer's grid) or, with `checkpoint: ''`, builds an UNTRAINED policy from `model_config` and
says so loudly (warning, `untrained: true` on /diagnostics). Acting never renders: the neural
field is dropped after loading (an untrained policy is built without it), and no 2D teacher is
built; only the language encoder the model was configured for (MiniLM for cpu, CLIP for paper).

Triggers: 'step_request' answers each StepRequest once with the first grid stamped after
`observe_after_ns` (a new episode id resets the policy; a repeated (episode, step) is ignored);
'every_frame' predicts on the latest grid (superseded grids count as 'frames_dropped'), step =
grids since the instruction. Refusals (Rejected): empty_instruction, unknown_instruction (not
among the checkpoint's training instructions, extra['instructions'], unless
accept_unknown_instructions), no_instruction,
no_gripper_state, bad_gripper_state; the grid contract: no_scene (no voxel scene received yet
on the voxelizer's latched /gnfactor/voxel_scene), scene_mismatch (that scene is not the
checkpoint's: every grid is refused, the differences named), bad_scene, and grid_mismatch (a
grid whose voxels do not fit the scene, the second line); and the
policy never acts on garbage (core.grid_check): grid_not_finite, grid_out_of_range,
grid_out_of_bounds, empty_grid. A refused grid is dropped (a pending request waits for the
next one); no keyframe comes of it.

The grid -> keyframe computation (grid check, instruction tokens, proprioception, select_action)
is the keyframe pipeline's GridToKeyframe stage (suite.keyframe_pipeline), the one evaluation
runs; this class decides when to predict and converts the messages.
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import time
from dataclasses import dataclass

import torch

from gnfactor_ros.core.device import resolve_device
from gnfactor_ros.data import messages, topics
from gnfactor_ros.data.clouds import cloud_to_grid, scene_difference
from gnfactor_ros.model.checkpoint import CheckpointError, load_checkpoint, read_checkpoint
from gnfactor_ros.paths import resolve_package_path
from gnfactor_ros.model.config import GNFactorConfig, load_config
from gnfactor_ros.model.policy import (GNFactorPolicy, PRECISIONS, PredictedKeyframe,
                                       TRANSLATION_DECODES)
from gnfactor_ros.motion.config import load_motion_config
from gnfactor_ros.motion.gripper_clearance import GripperClearance
from gnfactor_ros.suite.health import Health
from gnfactor_ros.suite.keyframe_pipeline import (GridToKeyframe, InstructionEncoder,
                                                  language_encoder)
from gnfactor_ros.core.params import param
from gnfactor_ros.data.protocol import KeyframeCommand, StepRequest, VOXEL_SCENE
from gnfactor_ros.suite.qmap import qmap_markers
from gnfactor_ros.core.rejection import Rejected

LOG = logging.getLogger(__name__)
TRIGGERS = ('step_request', 'every_frame')


@dataclass(frozen=True)
class PolicyConfig:
    checkpoint: str = param("checkpoint file or package://gnfactor_ros/... URL (default: the "
                            "shipped models/cpu/gnfactor.pt; '' = UNTRAINED random weights)")
    model_config: str = param("model config ('cpu', 'paper' or a path): scene of the grids")
    device: str = param("torch device: 'cpu' or 'cuda' (when available)")
    precision: str = param("network precision: 'fp32' or 'bf16' (the voxel encoder's first "
                           "conv under bf16 autocast, AMX on CPUs that have it, the rest "
                           "fp32; `gnfactor bench precision`: agreement and speed)")
    translation_decode: str = param("the keyframe inside its voxel: 'voxel_centre' (PerAct) or "
                                    "'local_mean' (moved by the Q distribution's 3x3x3 mean)")
    gripper_clearance: bool = param("send the most likely keyframe near the argmax whose "
                                    "gripper clears the table (motion_config's gripper boxes), "
                                    "not an argmax the executor would refuse at every "
                                    "remaining step")
    motion_config: str = param("the executor's motion config (config/ name or YAML path): "
                               "gripper boxes, TCP offset, table height")
    trigger: str = param("'step_request' (answer StepRequests) or 'every_frame'")
    top_k: int = param('translation voxels shown as Q-map markers')
    torch_threads: int = param('torch intra-op threads (0 = torch default)')
    language_model: str = param("language encoder model folder or hub id ('' = default)")
    seed: int = param('torch seed of the untrained weights')
    process_period_s: float = param('backstop: pending grids / requests are looked at on '
                                    'each input and at least this often')
    accept_unknown_instructions: bool = param('act on instructions the checkpoint was not '
                                              'trained on (else rejected: unknown_instruction)')

    def __post_init__(self) -> None:
        if self.trigger not in TRIGGERS:
            raise ValueError(f'trigger={self.trigger!r}: expected one of {TRIGGERS}')
        if self.precision not in PRECISIONS:
            raise ValueError(f'precision={self.precision!r}: expected one of {PRECISIONS}')
        if self.translation_decode not in TRANSLATION_DECODES:
            raise ValueError(f'translation_decode={self.translation_decode!r}: expected one of '
                             f'{TRANSLATION_DECODES}')
        if self.device.split(':')[0] not in ('cpu', 'cuda'):
            raise ValueError(f"device={self.device!r}: expected 'cpu' or 'cuda[:n]'")
        if self.top_k < 1 or self.torch_threads < 0 or not self.process_period_s > 0:
            raise ValueError(f'top_k={self.top_k}, torch_threads={self.torch_threads}, '
                             f'process_period_s={self.process_period_s}: expected >= 1, >= 0, '
                             '> 0')


class PolicyStartupError(ValueError):
    """The policy cannot start: missing checkpoint, grid mismatch, no language model."""


@dataclass(frozen=True)
class PolicyOutputs:
    keyframe: KeyframeCommand
    prediction: PredictedKeyframe
    keyframe_msg: object              # sensor_msgs/JointState on KEYFRAME
    pose_msg: object                  # geometry_msgs/PoseStamped on KEYFRAME_POSE
    markers_msg: object               # visualization_msgs/MarkerArray on QMAP_MARKERS


def _scene_difference(a: GNFactorConfig, b: GNFactorConfig) -> list[str]:
    return [f'{f.name} {getattr(a.scene, f.name)} vs {getattr(b.scene, f.name)}'
            for f in dataclasses.fields(a.scene)
            if getattr(a.scene, f.name) != getattr(b.scene, f.name)]


def known_instructions(config: PolicyConfig) -> tuple[str, ...]:
    """The instructions the checkpoint was trained on (its extra['instructions']); () = any."""
    if not config.checkpoint:
        return ()
    return tuple(str(t) for t in read_checkpoint(config.checkpoint)['extra'].get(
        'instructions', ()))


def build_policy(config: PolicyConfig, device: torch.device) -> tuple[GNFactorPolicy, bool]:
    """(policy in eval mode without renderer, untrained?) or PolicyStartupError."""
    expected = load_config(config.model_config)
    if config.checkpoint:
        try:
            found = resolve_package_path(config.checkpoint)
        except ValueError as error:
            raise PolicyStartupError(f'checkpoint: {error}') from None
        if not found.is_file():
            raise PolicyStartupError(f'checkpoint {config.checkpoint!r} does not exist ({found}):'
                                     ' expected a file written by save_checkpoint or gnfactor '
                                     "bench learning --ship (or checkpoint '')")
        try:
            policy, info = load_checkpoint(config.checkpoint, device=device)
        except CheckpointError as error:
            raise PolicyStartupError(str(error)) from None
        different = _scene_difference(info.config, expected)
        if different:
            raise PolicyStartupError(f'checkpoint {config.checkpoint!r} was trained on another '
                                     f'grid than model_config {config.model_config!r} (the '
                                     f'voxelizer\'s): {"; ".join(different)}')
        untrained = False
    else:
        torch.manual_seed(config.seed)
        # Acting never renders: an untrained policy is built without the neural field at all.
        policy = GNFactorPolicy(dataclasses.replace(expected, use_neural_field=False))
        policy.to(device).eval()
        untrained = True
        LOG.warning('*** UNTRAINED POLICY *** checkpoint is empty: model_config %r with random '
                    'weights (seed %d); its keyframes show the pipeline, not a skill',
                    config.model_config, config.seed)
    policy.renderer = None            # a loaded field's weights are for training only
    return policy, untrained


class PolicyRunner:
    """Inputs stored by the node's callbacks; `step(now_ns)` predicts when it should."""

    def __init__(self, config: PolicyConfig, health: Health | None = None, *,
                 language: InstructionEncoder | None = None) -> None:
        """language: an already loaded encoder to share (tests); None = build the model's."""
        self.config = config
        self.health = health or Health('policy')
        try:
            self.device = resolve_device(config.device)
            if config.torch_threads:
                torch.set_num_threads(config.torch_threads)
            self.policy, self.untrained = build_policy(config, self.device)
            self.policy.precision = config.precision
            self.policy.translation_decode = config.translation_decode
            if config.gripper_clearance:
                self.policy.gripper_clearance = GripperClearance.from_motion_config(
                    load_motion_config(config.motion_config)).clearance
            self.model = self.policy.config
            n = self.model.scene.voxel_size
            if config.top_k > n ** 3:
                raise ValueError(f'top_k={config.top_k}: expected at most N^3 = {n ** 3}')
            p = self.model.perceiver
            self.language = language if language is not None else language_encoder(
                p.lang_dim, p.lang_tokens, model=config.language_model, device=str(self.device))
            self.grid_to_keyframe = GridToKeyframe(self.policy, self.language, top_k=config.top_k)
        except PolicyStartupError:
            raise
        except (ValueError, FileNotFoundError) as error:       # config, device, MissingModel
            raise PolicyStartupError(str(error)) from None
        self.health.info['untrained'] = 'true' if self.untrained else 'false'
        self.health.info['checkpoint'] = config.checkpoint
        self.known = known_instructions(config)
        self.instruction = ''
        self._tokens: tuple[torch.Tensor, torch.Tensor] | None = None
        self._gripper: tuple[bool, tuple[float, float]] | None = None
        self._grid: object | None = None           # the grid message waiting to be used
        self._episode = -1                          # every_frame: instructions so far - 1
        self._frame_step = 0
        self._pending: StepRequest | None = None
        self._request_episode: int | None = None
        self._answered: collections.OrderedDict = collections.OrderedDict()
        self._refused: tuple | None = None          # (request, cause) already reported
        # Why grids are refused before they are read: the voxelizer's scene not yet received,
        # or not the checkpoint's. None once a matching scene came (on_scene).
        self._scene_refusal: Rejected | None = Rejected(
            'no_scene', f'no voxel scene yet on {VOXEL_SCENE}: expected the voxelizer\'s '
            'latched scene (N, bounds) before its grids are used')
        self.health.info['voxel_scene'] = 'none yet'

    # -- inputs ------------------------------------------------------------------------------
    def on_instruction(self, msg: object) -> None:
        text = msg.data.strip()
        if not text:
            raise Rejected('empty_instruction', f'instruction {msg.data!r} is empty: expected '
                           'words such as "push the red button" (keeping '
                           f'{self.instruction!r})')
        if text == self.instruction:
            return                                   # a latched repeat
        if self.known and text not in self.known and not self.config.accept_unknown_instructions:
            raise Rejected('unknown_instruction', f'instruction {text!r} is not one the '
                           f'checkpoint was trained on ({len(self.known)} known, e.g. '
                           f'{self.known[0]!r}); set accept_unknown_instructions to try it '
                           f'(keeping {self.instruction!r})')
        self._tokens = self.grid_to_keyframe.tokens(text)      # encoded once per instruction
        self.instruction = text
        self._episode += 1
        self._frame_step = 0
        LOG.info('instruction %r (%d tokens)', text, int(self._tokens[1].sum()))

    def on_scene(self, msg: object) -> None:
        """The voxelizer's grid contract (latched): grids are used only while it matches."""
        if self._grid is not None:
            # Held under the previous scene: which voxelizer made it is unknown now.
            self._grid = None
            self.health.count('grids_dropped_on_scene_change')
        try:
            different = scene_difference(msg.data, self.model.scene)
        except Rejected as error:
            self._scene_refusal = error
            self.health.info['voxel_scene'] = 'unreadable'
            raise
        if different:
            self._scene_refusal = Rejected(
                'scene_mismatch', f'the voxelizer\'s grids ({VOXEL_SCENE}) are not the '
                f'checkpoint\'s scene (voxelizer vs policy: {"; ".join(different)}): every '
                'grid is refused; give both nodes the same model_config')
            self.health.info['voxel_scene'] = 'MISMATCH ' + '; '.join(different)
            raise self._scene_refusal
        self._scene_refusal = None
        self.health.info['voxel_scene'] = 'matches the checkpoint'

    def on_gripper(self, msg: object) -> None:
        names = list(msg.name)
        missing = [n for n in topics.GRIPPER_JOINTS if n not in names]
        if missing or len(msg.position) != len(names):
            raise Rejected('bad_gripper_state', f'gripper state names {names} with '
                           f'{len(msg.position)} positions: expected '
                           f'{list(topics.GRIPPER_JOINTS)}')
        value = {n: float(p) for n, p in zip(names, msg.position)}
        self._gripper = (bool(topics.gripper_open(value['drive_joint'])),
                         (value['left_finger_joint'], value['right_finger_joint']))

    def on_step_request(self, msg: object) -> None:
        if self.config.trigger != 'step_request':
            return
        try:
            request = StepRequest.from_msg(msg)
        except ValueError as error:
            raise Rejected('bad_step_request', str(error)) from None
        key = (request.episode, request.step)
        if key in self._answered or self._pending == request:
            self.health.count('repeated_requests')
            return
        if request.episode != self._request_episode:
            self.grid_to_keyframe.reset()             # a new episode
            self._request_episode = request.episode
        if self._pending is not None:
            self.health.count('requests_superseded')
        self._pending = request
        if self._grid is not None and messages.stamp_ns(self._grid) <= request.observe_after_ns:
            self._grid = None                         # too old for this request

    def on_grid(self, msg: object) -> None:
        if self.config.trigger == 'every_frame':
            if self._grid is not None:
                self.health.count('frames_dropped')
            self._grid = msg
            return
        pending, held = self._pending, self._grid
        if pending is not None and held is not None \
                and messages.stamp_ns(held) > pending.observe_after_ns:
            return                                    # keep the FIRST grid after the request
        self._grid = msg

    # -- deciding ---------------------------------------------------------------------------
    def step(self, now_ns: int) -> PolicyOutputs | None:
        """Predict if a grid is due (a pending request with a fresh grid, or a new grid)."""
        if self.config.trigger == 'every_frame':
            if self._grid is None:
                return None
            grid_msg, self._grid = self._grid, None
            self._missing_input(None)
            outputs = self._predict(grid_msg, self._episode, self._frame_step, now_ns)
            self._frame_step += 1
            return outputs
        request, grid_msg = self._pending, self._grid
        if request is None or grid_msg is None \
                or messages.stamp_ns(grid_msg) <= request.observe_after_ns:
            return None
        if self._missing_input(request):
            return None
        try:
            outputs = self._predict(grid_msg, request.episode, request.step, now_ns)
        except Rejected:
            self._grid = None                         # a bad grid: wait for the next one
            raise
        self._pending, self._grid = None, None
        self._answered[(request.episode, request.step)] = True
        while len(self._answered) > 10_000:
            self._answered.popitem(last=False)
        return outputs

    def _missing_input(self, request: StepRequest | None) -> bool:
        """False when instruction and gripper state are there; else Rejected, once per
        pending request (then True: keep waiting quietly)."""
        cause = ('no_instruction' if self._tokens is None else
                 'no_gripper_state' if self._gripper is None else '')
        if not cause:
            self._refused = None
            return False
        if request is not None and self._refused == (request, cause):
            return True
        self._refused = (request, cause)
        text = ('no instruction yet on /instruction' if cause == 'no_instruction'
                else f'no gripper state yet on {topics.GRIPPER_STATES}')
        raise Rejected(cause, f'cannot predict: {text}')

    def _predict(self, grid_msg: object, episode: int, step: int,
                 now_ns: int) -> PolicyOutputs:
        if self._scene_refusal is not None:
            raise self._scene_refusal
        start = time.perf_counter()
        stamp = messages.stamp_ns(grid_msg)
        grid = cloud_to_grid(grid_msg, self.model.scene)                      # (10, N, N, N)
        decoded = time.perf_counter()
        gripper_open, fingers = self._gripper
        # check_grid (the model turns anything into a keyframe), tokens, select_action.
        prediction = self.grid_to_keyframe.predict(
            grid, instruction=self.instruction, gripper_open=gripper_open,
            finger_positions=fingers, step=step)
        self.health.latency('decode_grid', decoded - start)
        self.health.latency('predict', time.perf_counter() - decoded)
        self.health.latency('end_to_end', max(0, now_ns - stamp) / 1e9
                            + time.perf_counter() - start)
        self.health.count('keyframes')
        if prediction.candidate_rank > 0:
            self.health.count('keyframes_replaced_to_clear_the_table')
        elif (prediction.gripper_clearance_m or 0.0) < 0:
            self.health.count('keyframes_whose_gripper_enters_the_table')
        if self.untrained:
            self.health.count('untrained_predictions')
        keyframe = KeyframeCommand(
            episode=episode, step=step, position=prediction.position,
            quaternion_xyzw=prediction.quaternion_xyzw, gripper_open=prediction.gripper_open,
            ignore_collision=prediction.ignore_collision, source_stamp_ns=stamp)
        return PolicyOutputs(
            keyframe=keyframe, prediction=prediction, keyframe_msg=keyframe.to_msg(),
            pose_msg=messages.pose_stamped(prediction.position, prediction.quaternion_xyzw,
                                           stamp, 'base'),
            markers_msg=qmap_markers(prediction, self.model.scene, stamp))
