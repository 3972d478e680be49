"""Fault cases about processes: the launcher under signals, node start-up, bags, the cwd.

Each starts what a user would: `gnfactor launch <profile>` (as `python -P -m
gnfactor_ros.cli.main`, the console script's code), or a node by the launcher's own command
line (launch.process.node_command). The launched profiles hold the two cheapest nodes that
spin (the stand-in and the executor) so a case costs seconds, not a policy's start-up.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import pty
import re
import select
import signal
import subprocess
import sys
import termios
import threading
import time
from pathlib import Path

import yaml

from gnfactor_ros.bench.fault_case import fault, FaultEnv
from gnfactor_ros.bench.faults_inputs import folder_with_bad_bags, short_bag
from gnfactor_ros.launch.process import die_with_parent, node_command, ros_environment

# The start-up line of each node once it spins (what a case waits for before the fault).
READY = {'xarm7_sim': 'kinematic stand-in at home',
         'linear_motion_executor': 'planning with xarm7'}
STARTED = re.compile(r'\[launch\] started (\w+) \(pid (\d+)\)')
GNFACTOR = (sys.executable, '-P', '-m', 'gnfactor_ros.cli.main')


class Spawned:
    """A process in its own session, its output lines read by a thread (pipe or terminal).

    terminal=True gives it a pseudo-terminal as its controlling terminal (stdin, stdout and
    stderr), as a shell window would; hang_up() closes that terminal. The process gets SIGTERM
    if this one dies (launch.process.die_with_parent): a fault run never leaves it behind.
    """

    def __init__(self, label: str, command: list[str], env: dict[str, str], *,
                 cwd: Path | None = None, terminal: bool = False) -> None:
        self.label = label
        self.lines: list[str] = []
        parent = die_with_parent(os.getpid())
        if terminal:
            master, slave = pty.openpty()

            def preexec() -> None:
                fcntl.ioctl(0, termios.TIOCSCTTY, 0)      # a session leader takes its tty
                if parent is not None:
                    parent()
            self.process = subprocess.Popen(command, env=env, cwd=cwd, stdin=slave,
                                            stdout=slave, stderr=slave, start_new_session=True,
                                            preexec_fn=preexec)
            os.close(slave)
            self._fd = master
        else:
            self.process = subprocess.Popen(command, env=env, cwd=cwd, stdout=subprocess.PIPE,
                                            stderr=subprocess.STDOUT, start_new_session=True,
                                            preexec_fn=parent)
            self._fd = self.process.stdout.fileno()
        self._stop = threading.Event()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        pending = b''
        while not self._stop.is_set():
            if not select.select([self._fd], [], [], 0.1)[0]:
                continue
            try:
                chunk = os.read(self._fd, 65536)
            except OSError:                       # EIO: the terminal's last writer is gone
                break
            if not chunk:
                break
            *complete, pending = (pending + chunk).split(b'\n')
            self.lines.extend(c.decode(errors='replace').rstrip('\r') for c in complete)
        if pending:
            self.lines.append(pending.decode(errors='replace').rstrip('\r'))

    def poll(self) -> int | None:
        return self.process.poll()

    def has(self, text: str) -> bool:
        return any(text in line for line in list(self.lines))

    def hang_up(self) -> None:
        """Close the terminal (as closing its window does): the kernel sends SIGHUP."""
        self._stop.set()
        self._reader.join(timeout=5.0)
        os.close(self._fd)
        self._fd = -1

    def close(self) -> None:
        if self.process.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.process.pid, signal.SIGKILL)
        self.process.wait(timeout=10)
        self._stop.set()
        self._reader.join(timeout=5.0)
        if self.process.stdout is not None:
            self.process.stdout.close()
        elif self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


def pids_alive(pids: list[int]) -> list[int]:
    alive = []
    for pid in pids:
        try:
            status = Path(f'/proc/{pid}/status').read_text()
        except OSError:                    # gone (between the listing and the read, too)
            continue
        if 'zombie' not in status.lower():
            alive.append(pid)
    return alive


def _kill(pids: list[int]) -> None:
    """A failed case must not leave nodes running on the machine."""
    for pid in pids_alive(pids):
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)


def started(run: Spawned) -> dict[str, int]:
    """node -> pid from the launcher's '[launch] started <node> (pid N)' lines."""
    return {m.group(1): int(m.group(2)) for m in map(STARTED.search, list(run.lines)) if m}


def launch(env: FaultEnv, nodes: dict[str, dict], *, terminal: bool = False) -> Spawned:
    """`gnfactor launch` of a profile holding `nodes` (until Ctrl-C), on a private domain."""
    folder = env.folder('launch')
    profile = folder / 'profile.yaml'
    profile.write_text(yaml.safe_dump({'description': 'fault suite', 'until': '',
                                       'nodes': nodes}))
    command = [*GNFACTOR, 'launch', str(profile), '--out', str(folder / 'run'),
               '--domain-id', str(env.domain_id())]
    run = Spawned('launch', command, dict(os.environ, ROS_LOG_DIR=str(folder / 'log'),
                                          PYTHONUNBUFFERED='1'), terminal=terminal)
    env.on_close(lambda: _kill(list(started(run).values())))
    env.on_close(run.close)
    return run


def ready(env: FaultEnv, run: Spawned, nodes: dict[str, str]) -> dict[str, int]:
    """Wait until every node of `nodes` started and logged its text (None: started only)."""
    def said(node: str, text: str | None) -> bool:
        return text is None or any(line.startswith(f'[{node}] ') and text in line
                                   for line in list(run.lines))

    def all_ready() -> dict[str, int] | None:
        pids = started(run)
        if set(pids) == set(nodes) and all(said(n, t) for n, t in nodes.items()):
            return pids
        return None
    return env.wait(all_ready, 120, f'{", ".join(nodes)} started and ready', (run,))


def exit_code(env: FaultEnv, process: Spawned, timeout_s: float, what: str) -> int:
    env.wait(lambda: process.poll() is not None, timeout_s, what)
    return process.poll()


def gone(pids: list[int], timeout_s: float) -> list[int]:
    """The pids still running after up to `timeout_s`."""
    deadline = time.monotonic() + timeout_s
    while pids_alive(pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    return pids_alive(pids)


# -- 1: the launcher under signals ---------------------------------------------------------------
@fault('1: launcher gets SIGTERM (kill, systemd, a supervisor)',
       "exit 143, 'SIGTERM received: stopping all nodes'; every node gone", timeout_s=150)
def launcher_sigterm(env: FaultEnv) -> tuple[str, bool]:
    run = launch(env, {node: {} for node in READY})
    pids = ready(env, run, READY)
    run.process.send_signal(signal.SIGTERM)                # the launcher alone, not its group
    code = exit_code(env, run, 60, 'the launcher to exit after SIGTERM')
    left = gone(list(pids.values()), 30)
    said = run.has('SIGTERM received: stopping all nodes')
    return (f'exit {code}; said so: {said}; {len(pids) - len(left)} of {len(pids)} nodes gone',
            code == 128 + signal.SIGTERM and said and not left)


@fault('1: launcher\'s terminal closed (SIGHUP)',
       'exit 129; every node gone (the stop does not depend on printing)', timeout_s=150)
def launcher_sighup(env: FaultEnv) -> tuple[str, bool]:
    run = launch(env, {node: {} for node in READY}, terminal=True)
    pids = ready(env, run, READY)
    run.hang_up()
    code = exit_code(env, run, 60, 'the launcher to exit after the hang-up')
    left = gone(list(pids.values()), 30)
    return (f'exit {code}; {len(pids) - len(left)} of {len(pids)} nodes gone',
            code == 128 + signal.SIGHUP and not left)


@fault('1: launcher SIGKILLed', 'its nodes follow it (parent-death SIGTERM): every node gone',
       timeout_s=150)
def launcher_sigkill(env: FaultEnv) -> tuple[str, bool]:
    run = launch(env, {node: {} for node in READY})
    pids = ready(env, run, READY)
    run.process.kill()
    code = exit_code(env, run, 30, 'the launcher to die')
    left = gone(list(pids.values()), 60)
    return (f'launcher exit {code}; {len(pids) - len(left)} of {len(pids)} nodes gone',
            code == -signal.SIGKILL and not left)


@fault('probe: a killed policy node', "launcher: 'policy died (exit code -9): stopping all "
       "nodes', the other node stopped, exit 1", timeout_s=150)
def killed_policy(env: FaultEnv) -> tuple[str, bool]:
    # Killed while it loads (the start-up of a policy is long here): the launcher sees a node
    # exit the same way at any time; the stand-in is the node that must be stopped with it.
    run = launch(env, {'xarm7_sim': {}, 'policy': {'checkpoint': ''}})
    pids = ready(env, run, {'xarm7_sim': READY['xarm7_sim'], 'policy': None})
    os.kill(pids['policy'], signal.SIGKILL)
    code = exit_code(env, run, 60, 'the launcher to stop the run')
    said = run.has('policy died (exit code -9): stopping all nodes')
    left = gone(list(pids.values()), 30)
    return (f'exit {code}; reported: {said}; {len(pids) - len(left)} of {len(pids)} nodes gone',
            code == 1 and said and not left)


# -- 7: parameters -------------------------------------------------------------------------------
@fault('7: unknown -p, unknown in a params file, non-finite -p (node start)',
       'each node exits 1 with one line naming the parameter (the known ones listed)')
def node_parameters(env: FaultEnv) -> tuple[str, bool]:
    from gnfactor_ros.core.params import node_file
    node = 'linear_motion_executor'
    typo = env.folder('params') / f'{node}.yaml'
    typo.write_text(node_file(node).read_text() + '    stale_aftr_s: 1.0\n')
    domain = env.domain_id()
    cases = {'-p stale_after': (env.node(node, domain, extra_args=('-p', 'stale_after:=1.0')),
                                "unknown parameters ['stale_after'] (known: "),
             'params file': (env.node(node, domain, params_file=typo),
                             "unknown parameters ['stale_aftr_s']"),
             '-p .inf': (env.node(node, domain, extra_args=('-p', 'stale_after_s:=.inf')),
                         'stale_after_s=inf: expected a finite number')}
    env.wait(lambda: all(p.poll() is not None for p, _ in cases.values()), 60,
             'the three nodes to exit')
    seen, ok = [], True
    for name, (process, words) in cases.items():
        fatal = [line for line in process.lines if 'cannot start' in line]
        named = len(fatal) == 1 and words in fatal[0]
        seen.append(f'{name}: exit {process.poll()}, named: {named}')
        ok = ok and process.poll() == 1 and named and 'Traceback' not in process.output()
    return '; '.join(seen), ok


@fault("7: malformed --set value (`--set 'policy.top_k=[1,'`)",
       'exit 2, one stderr line naming it, no node started')
def malformed_set(env: FaultEnv) -> tuple[str, bool]:
    out = env.folder('set') / 'run'
    env.doing = 'running gnfactor launch'
    result = subprocess.run([*GNFACTOR, 'launch', 'replay', '--set', 'policy.top_k=[1,', '--out',
                             str(out), '--timeout', '30'], capture_output=True, text=True,
                            env=dict(os.environ), timeout=120)
    lines = result.stderr.strip().splitlines()
    one = len(lines) == 1 and 'is not valid YAML' in lines[0] and 'policy.top_k' in lines[0]
    nothing = 'started' not in result.stdout and not out.exists()
    return (f'exit {result.returncode}; {len(lines)} stderr line(s): '
            f'{lines[0] if lines else ""}; nothing started: {nothing}',
            result.returncode == 2 and one and nothing)


# -- 8 and 9: bags -------------------------------------------------------------------------------
@fault('8: replay of a folder with a truncated and a corrupt bag (bag_play node)',
       'each bad bag one line, the good ones played whole, exit 0')
def replay_skips_bad_bags(env: FaultEnv) -> tuple[str, bool]:
    from gnfactor_ros.data import topics
    from gnfactor_ros.data.bag_reader import read_messages
    played = [topics.INSTRUCTION, topics.JOINT_STATES]     # joint states are in every chunk
    folder = folder_with_bad_bags(env, 'truncated', 'damaged_chunk')
    play = env.node('bag_play', env.domain_id(), bag=str(folder), rate=10.0,
                    start_delay_s=0.5, topics=played)
    env.wait(lambda: play.poll() is not None, 90, 'bag_play to finish')
    output = play.output()
    skipped = f'skipping bag {folder / "b0_truncated"}: truncated' in output
    corrupt = f'bag {folder / "b1_damaged_chunk"}: corrupt' in output
    done = re.search(r'done: (\d+) messages published, 2 bad bag\(s\) skipped', output)
    whole = sum(1 for _ in read_messages(short_bag(), set(played)))
    published = int(done.group(1)) if done else 0
    return (f'exit {play.poll()}; truncated named: {skipped}; corrupt named: {corrupt}; '
            f'{published} messages published (2 whole bags: {2 * whole})',
            play.poll() == 0 and skipped and corrupt and published > 2 * whole
            and 'Traceback' not in output)


@fault('9: bag_record SIGKILLed mid-stream, then `gnfactor bag reindex`',
       'unreadable before; after: an in-order prefix of what was sent, holding everything '
       'sent 2 s before the kill', timeout_s=90)
def killed_recording(env: FaultEnv) -> tuple[str, bool]:
    import numpy as np
    from rosbags.rosbag2 import Reader

    from gnfactor_ros.data import messages, topics
    from gnfactor_ros.data.bag_reader import read_messages
    from gnfactor_ros.ros import qos
    from gnfactor_ros.suite.health import DIAGNOSTIC_ARRAY, diagnostic_values
    from gnfactor_ros.data.protocol import DIAGNOSTICS
    domain = env.domain_id()
    output = env.folder('record') / 'killed'
    record = env.node('bag_record', domain, output=str(output), topics=[topics.JOINT_STATES])
    probe = env.probe(domain)
    probe.subscribe(DIAGNOSTICS, DIAGNOSTIC_ARRAY, qos.STATE)
    # Deep enough that DDS keeps every message for a recorder stalled by a busy machine.
    publish = probe.publisher(topics.JOINT_STATES, messages.JOINT_STATE,
                              qos.from_bag(topics.STATE_QOS._replace(depth=200)))

    def matched() -> bool:
        for msg in reversed(probe.messages(DIAGNOSTICS)):
            values = diagnostic_values(msg).get('gnfactor_ros: bag_record')
            if values is not None:
                return values.get('topics_with_publishers') == '1'
        return False
    env.wait(matched, 30, 'bag_record to match the publisher', (record,))
    env.wait(lambda: publish.publisher.get_subscription_count() == 1, 20, 'the subscription')
    sent = []                                   # (time.monotonic() at publish, index)
    for index in range(150):                    # 3 s at 50 Hz; the index in the stamp
        publish(messages.joint_state(topics.ARM_JOINTS, np.zeros(7), None, index))
        sent.append(time.monotonic())
        time.sleep(0.02)
    record.process.kill()                       # SIGKILL while messages still arrive
    record.process.wait(10)
    try:
        Reader(output / f'{output.name}.mcap').open()
        unreadable = False
    except Exception:                           # noqa: BLE001 - rosbags' ReaderError
        unreadable = True
    no_metadata = not (output / 'metadata.yaml').exists()
    # As a user runs it: the command line, in its own process.
    code = subprocess.run([*GNFACTOR, 'bag', 'reindex', str(output)], capture_output=True,
                          text=True, env=dict(os.environ), timeout=120).returncode
    kept = [messages.stamp_ns(item.msg) for item in read_messages(output, {topics.JOINT_STATES})]
    early = sum(1 for t in sent if t < sent[-1] - 2.0)
    in_order = kept == list(range(len(kept)))
    return (f'before: unreadable {unreadable}, no metadata {no_metadata}; reindex exit {code}: '
            f'kept {len(kept)} of {len(sent)} in order: {in_order} ({early} sent 2 s before '
            'the kill)', unreadable and no_metadata and code == 0 and in_order
            and early <= len(kept) <= len(sent))


@fault('9: sim record into a folder holding one of its bags',
       'exit 2, one line naming the bag and --resume, nothing recorded')
def sim_record_existing(env: FaultEnv) -> tuple[str, bool]:
    from gnfactor_ros.sim.demos import demo_paths
    out = env.folder('sim_record')
    first = demo_paths('push_button', 2, out, first_seed=3)[0]
    first.mkdir()
    (first / 'metadata.yaml').write_text('recorded before\n')
    result = subprocess.run([*GNFACTOR, 'sim', 'record', '--task', 'push_button', '--episodes',
                             '2', '--out', str(out), '--no-orbit', '--first-seed', '3'],
                            capture_output=True, text=True, env=dict(os.environ), timeout=120)
    code, lines = result.returncode, result.stderr.strip().splitlines()
    one = len(lines) == 1 and str(first) in lines[0] and '--resume' in lines[0]
    untouched = sorted(out.iterdir()) == [first] and \
        (first / 'metadata.yaml').read_text() == 'recorded before\n'
    return (f'exit {code}; {len(lines)} line(s) naming it and --resume: {one}; nothing '
            f'recorded: {untouched}', code == 2 and one and untouched)


# -- 10: the installed package -------------------------------------------------------------------
@fault('10: a ./gnfactor_ros in the current directory',
       'a node started as the launcher starts it runs the installed package; a plain '
       '`python -m` would import the stray one (control)')
def stray_checkout(env: FaultEnv) -> tuple[str, bool]:
    bogus = 'bogus gnfactor_ros imported from the current directory'
    cwd = env.folder('stray')
    (cwd / 'gnfactor_ros' / 'nodes').mkdir(parents=True)
    for init in (cwd / 'gnfactor_ros' / '__init__.py',
                 cwd / 'gnfactor_ros' / 'nodes' / '__init__.py'):
        init.write_text(f'raise ImportError({bogus!r})\n')
    control = subprocess.run([sys.executable, '-m', 'gnfactor_ros.nodes.xarm7_sim', '--help'],
                             cwd=cwd, env=dict(os.environ), capture_output=True, text=True,
                             timeout=60)
    shadowed = bogus in control.stderr
    node = Spawned('xarm7_sim', node_command('xarm7_sim'),
                   ros_environment(env.domain_id(), env.work / 'ros_log'), cwd=cwd)
    env.on_close(node.close)
    env.wait(lambda: node.has(READY['xarm7_sim']) or node.poll() is not None, 60,
             'the stand-in to start')
    ran = node.has(READY['xarm7_sim'])
    # Not at once: a SIGINT within a few ms of the start-up line kills the node by the signal
    # (exit -2, no traceback) before it spins; that is not what this case is about.
    time.sleep(0.5)
    node.process.send_signal(signal.SIGINT)
    code = exit_code(env, node, 30, 'the stand-in to stop')
    imported = node.has(bogus)
    return (f'node ran the installed package: {ran and not imported} (exit {code}); control '
            f'`python -m` imported the stray one: {shadowed}',
            ran and not imported and code == 0 and shadowed)


# -- 12: a cell without drivers says so ----------------------------------------------------------
@fault("12: launch real's edge nodes with no camera or arm driver",
       "camera_ingest: 'waiting for camera 'front' colour on /front/color/image_raw ...'; "
       "executor: 'waiting for joint states on /xarm/joint_states ...' and the instruction")
def says_what_it_waits_for(env: FaultEnv) -> tuple[str, bool]:
    from gnfactor_ros.data import topics
    domain = env.domain_id()
    ingest = env.node('camera_ingest', domain)
    executor = env.node('linear_motion_executor', domain, request_steps=True)
    wanted = {ingest: f"waiting for camera 'front' colour on {topics.color_topic('front')}",
              executor: f'waiting for joint states on {topics.JOINT_STATES}'}
    env.wait(lambda: all(any(text in line for line in p.lines) for p, text in wanted.items()),
             45, 'both nodes to say what they wait for', (ingest, executor))
    instruction = any(f'an instruction on {topics.INSTRUCTION}' in line
                      for line in executor.lines)
    line = next(x for x in ingest.lines if wanted[ingest] in x)
    return (f'both said it, e.g. "{line.split("] ", 2)[-1][:110]}"; executor names the '
            f'instruction: {instruction}', instruction)


CASES = (launcher_sigterm, launcher_sighup, launcher_sigkill, node_parameters, malformed_set,
         replay_skips_bad_bags, killed_recording, sim_record_existing, stray_checkout,
         says_what_it_waits_for, killed_policy)
