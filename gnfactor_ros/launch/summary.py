"""The end-of-run summary as text: what a person reads when `gnfactor launch` ends."""

from __future__ import annotations

from pathlib import Path


def _table(header: list[str], rows: list[list[object]]) -> list[str]:
    lines = ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    lines += ['| ' + ' | '.join(str(v) for v in row) + ' |' for row in rows]
    return lines


def format_summary(summary: dict) -> str:
    """Markdown: model state, episodes / keyframe errors, per-stage and end-to-end latency."""
    out = [f'## gnfactor launch {summary.get("profile", "?")}: summary', '']
    model = summary.get('model', '?')
    if str(model).startswith('UNTRAINED'):
        out += ['**The model is untrained (random weights): the numbers below measure the '
                'plumbing, not the policy.** Train one with `gnfactor train` and pass '
                '`--checkpoint`.', '']
    else:
        out += [f'model: {model}', '']
    out.append(f'keyframes predicted: {summary.get("keyframes", 0)}')
    if 'episodes' in summary:
        out.append(f'episodes: {summary["episodes"]}, success rate '
                   f'{summary["success_rate"]:.1%}')
        out += _table(['task', 'success'], [[t, f'{v:.1%}'] for t, v in
                                            summary['per_task_success'].items()])
    replay = summary.get('replay')
    if replay:
        out += ['', f'replay: {replay["steps_answered"]}/{replay["steps_expected"]} demo '
                f'keyframe steps answered']
        keys = ['answered', 'translation_cm_median', 'rotation_deg_median', 'rotation_accuracy',
                'gripper_accuracy']
        rows = [[r['task'], *(r.get(k, '-') for k in keys)]
                for r in [*replay['per_task'], replay['all']]]
        out += _table(['task', 'answered', 'translation err cm (median)',
                       'rotation err deg (median)', 'rotation acc', 'gripper acc'], rows)
        if replay.get('bad_bags'):
            out += ['', f'bad bags skipped ({len(replay["bad_bags"])}):']
            out += [f'- {line}' for line in replay['bad_bags']]
    if summary.get('motion'):
        out += ['', 'motion: ' + ', '.join(f'{k} {v}' for k, v in summary['motion'].items())]
        if summary.get('refusals'):
            out.append('refusals: ' + ', '.join(f'{k} {v}'
                                                for k, v in summary['refusals'].items()))
    e2e = summary.get('end_to_end_ms')
    out += ['', 'latency (ms, median per stage from each node\'s /diagnostics):']
    rows = [[stage, value] for stage, value in summary.get('stages_ms', {}).items()]
    if e2e:
        rows.append(['end to end (camera stamp -> keyframe), median / p95',
                     f'{e2e["median"]} / {e2e["p95"]}'])
    out += _table(['stage', 'ms'], rows)
    if summary.get('rejected'):
        out += ['', 'rejected inputs: ' + ', '.join(f'{k} {v}' for k, v in
                                                    summary['rejected'].items())]
    if summary.get('dropped'):
        out.append('frames dropped (latest-only by design): '
                   + ', '.join(f'{k} {v}' for k, v in summary['dropped'].items()))
    return '\n'.join(out)


def plot_summary(summary: dict, path: Path) -> Path | None:
    """summary.png: per-task replay errors or sim success, and the per-stage latencies."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    stages = summary.get('stages_ms', {})
    replay = summary.get('replay')
    per_task = summary.get('per_task_success')
    if not stages and not replay and not per_task:
        return None
    figure, (left, right) = plt.subplots(1, 2, figsize=(12, 4.5))
    if replay:
        rows = [r for r in replay['per_task'] if r.get('answered')]
        left.bar([r['task'] for r in rows], [r['translation_cm_median'] for r in rows],
                 color='tab:blue')
        left.set_ylabel('translation error, cm (median)')
        left.set_title('replay: predicted vs demo keyframes')
    elif per_task:
        left.bar(list(per_task), [100 * v for v in per_task.values()], color='tab:green')
        left.set_ylabel('success %')
        left.set_ylim(0, 100)
        left.set_title(f'sim: {summary["episodes"]} episodes')
    left.tick_params(axis='x', rotation=30)
    right.barh(list(stages), list(stages.values()), color='tab:orange')
    right.set_xscale('log')
    right.set_xlabel('median latency, ms (log)')
    right.set_title('per stage (/diagnostics)')
    untrained = str(summary.get('model', '')).startswith('UNTRAINED')
    figure.suptitle(f'gnfactor launch {summary.get("profile")}'
                    + (': UNTRAINED model (random weights)' if untrained else ''))
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)
    return path
