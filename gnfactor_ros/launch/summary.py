"""The end-of-run summary as text: what a person reads when `gnfactor launch` ends."""

from __future__ import annotations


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
                'plumbing, not the policy.** Train one with issue 6\'s `gnfactor train` and '
                'pass `--checkpoint`.', '']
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
