"""Does GNFactor's field already know which button is which colour? (probe, not shipped)

For the first frame of push_button on 6 held-out layouts (seed 0's evaluation layouts): the
shipped GNFactor's volume from the real keyframe pipeline, its field decoded on each
button cap's top face (density-weighted, no rendering), de-standardized to the teacher's
space. Each button cap's voxels are scored against the MiniLM embedding of every colour's
description ('red button', ...), the sim_semantic teacher's own targets, and against the
instruction's mean token ('push the red button'). Reported: how often the cap whose colour is
named scores highest among the scene's three caps. Chance is 1 in 3.

Usage: python bench/learning_grounding/field_colour_probe.py [CHECKPOINT]
"""
import sys

import numpy as np
import torch

from gnfactor_ros.foundation import LanguageEncoderConfig, build_language_encoder
from gnfactor_ros.model.heads import masked_token_mean
from gnfactor_ros.sim.cell import SimCell
from gnfactor_ros.suite.keyframe_pipeline import KeyframeQuery
from gnfactor_ros.training.evaluate import CheckpointPolicy, episode_seed

torch.set_num_threads(1)
checkpoint = sys.argv[1] if len(sys.argv) > 1 else 'models/cpu/gnfactor.pt'
acting = CheckpointPolicy(checkpoint)
policy = acting.policy
language = build_language_encoder(LanguageEncoderConfig(backend='minilm', max_tokens=77))


def pooled(text: str) -> torch.Tensor:
    e = language.encode(text)
    return masked_token_mean(e.tokens.float()[None], e.mask.bool()[None])[0]      # (D,)


cell = SimCell(render='front')
hits = {'description': 0, 'instruction': 0}
total = 0
for layout in [episode_seed(0, e) for e in range(6)]:
    observation = cell.reset('push_button', 0, layout)
    task, data = cell.task, cell.physics.data
    caps = [data.geom(f'{b.key}/cap').xpos.copy() for b in task.buttons]           # 3 x (3,)
    image = observation.images['front']
    step = acting.pipeline.run(KeyframeQuery(
        image.rgb, image.depth, observation.calibration.cameras['front'],
        observation.instruction, True, tuple(observation.finger_positions), 0))
    grid = step.voxels.grid.to(policy.device)[None]                       # (1, 10, N, N, N)
    with torch.no_grad():
        said = language.encode(observation.instruction)
        volume = policy.encode(grid, said.tokens.float()[None].to(policy.device),
                               said.mask.bool()[None].to(policy.device))  # (1, C, N, N, N)
        # Points where the field was supervised: on and just under each cap's top face
        # (a 5 x 5 patch 1.2 cm wide, 0-6 mm deep), weighted by the field's own density.
        xy = np.stack(np.meshgrid(np.linspace(-0.006, 0.006, 5), np.linspace(-0.006, 0.006, 5),
                                  np.linspace(-0.006, 0.0, 3), indexing='ij'), -1).reshape(-1, 3)
        tops = [cap + np.array([0.0, 0.0, 0.009]) for cap in caps]
        points = np.stack([top + xy for top in tops])                               # (3, 75, 3)
        pts = torch.tensor(points, dtype=torch.float32)[None]                       # (1, 3, 75, 3)
        field = policy.renderer.field
        dirs = torch.zeros(1, 3, 3)
        dirs[..., 2] = -1.0                                                         # looking down
        out = field(pts, dirs, volume, policy.bounds_min, policy.bounds_max)
        weights = out.density[0] / out.density[0].sum(1, keepdim=True).clamp_min(1e-6)  # (3, 75)
        feature = (out.feature[0] * weights[..., None]).sum(1)                      # (3, F)
        if hasattr(policy, 'feature_mean'):
            feature = feature * policy.feature_std + policy.feature_mean
        feature = torch.nn.functional.normalize(feature, dim=-1)
    # Every colour present in the scene is asked for in turn.
    for target, colour in enumerate(task.colours):
        for key, text in (('description', f'{colour} button'),
                          ('instruction', f'push the {colour} button')):
            query = torch.nn.functional.normalize(pooled(text), dim=0)
            scores = feature @ query                                                # (3,)
            hits[key] += int(int(scores.argmax()) == target)
        total += 1
    # Which description does each cap's decoded feature match best, among all 12 colours'
    # buttons, the table and the background (the teacher's own vocabulary here)?
    vocabulary = [f'{c} button' for c in task.variations] + ['table', 'background']
    bank = torch.nn.functional.normalize(torch.stack([pooled(t) for t in vocabulary]), dim=1)
    best = [vocabulary[int(i)] for i in (feature @ bank.T).argmax(1)]
    ranks = [int((feature[k] @ bank.T > feature[k] @ bank[task.variations.index(c)]).sum())
             for k, c in enumerate(task.colours)]
    print(layout, list(map(str, task.colours)), 'best match', best, 'rank of own colour', ranks,
          flush=True)
print({k: f'{v}/{total} ({100 * v / total:.0f}%)' for k, v in hits.items()}, 'chance 33%')
