"""SuiteNode: the shell every gnfactor_ros node shares, and `run_node`, every node's main().

- Parameters: each field of the node's config dataclass (gnfactor_ros.core.params) is declared
  with its description and the default of config/<node>.yaml; the values it ends up with (file,
  --params-file, -p) build the config, validated by the dataclass.
- Messages travel as CDR bytes (`raw=True` subscriptions, publishing bytes) and are
  (de)serialized through rosbags' Jazzy typestore, so the node's logic in gnfactor_ros.suite gets
  the same message objects as the bag tools and tests, without rclpy (see data/messages.py).
- A bad message never kills a node: `Rejected(cause, text)` or ValueError from the logic is
  counted per cause on /diagnostics and logged at most once per cause per `LOG_EVERY_S`.
  Any other exception in a callback is logged with its traceback, counted as
  'internal_error', and the node carries on.
"""

from __future__ import annotations

import importlib
import math
import signal
import time
import traceback
from typing import Any, Callable, TypeVar

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.signals import SignalHandlerOptions

from gnfactor_ros.data import messages
from gnfactor_ros.data.trajectory_messages import BOOL
from gnfactor_ros.ros import qos as qos_profiles
from gnfactor_ros.ros.stop_signals import StopSignals
from gnfactor_ros.runtime import keep_freed_memory
from gnfactor_ros.suite.estop import APPLY, COPY, EstopFilter, EstopSample
from gnfactor_ros.suite.health import DIAGNOSTIC_ARRAY, Health
from gnfactor_ros.core.params import build_config, description, field_types, node_defaults
from gnfactor_ros.data.protocol import DIAGNOSTICS, EMERGENCY_STOP
from gnfactor_ros.core.rejection import Rejected
from gnfactor_ros.suite.waiting import InputWatch

C = TypeVar('C')
LOG_EVERY_S = 2.0
SPIN_TIMEOUT_S = 0.1        # how long a stop request can wait for the loop to see it
# Once a node has stopped spinning, its process ends within this even if the clean-up or the
# interpreter's exit hangs: the kernel's SIGALRM ends it. Seen once under a load of 6 on the
# 2-core VM: a policy node logged 'stopping on SIGTERM' (its launcher killed) and was still
# there 90 s later; a node must never outlive its launcher on a real cell.
EXIT_BOUND_S = 20


def message_class(msgtype: str) -> type:
    """rclpy's class for 'pkg/msg/Name'."""
    package, _, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{package}.msg'), name)


class StartupError(RuntimeError):
    """A node cannot start (missing checkpoint, bad parameter): one clear line, exit code 1."""


class SuiteNode(Node):
    """rclpy Node + config from parameters + raw typestore I/O + throttled rejection + health."""

    EXIT_BOUND_S: float | None = EXIT_BOUND_S     # run_node: seconds from the stop to the exit

    def __init__(self, node_name: str, config_cls: type[C], *,
                 diagnostics_period_s: float = 1.0) -> None:
        super().__init__(node_name)
        self.health = Health(self.get_name())
        self._last_log: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}
        self.exit_code: int | None = None
        try:
            self.config = self._declare_config(node_name, config_cls)
        except (ValueError, FileNotFoundError) as error:
            raise StartupError(str(error)) from None
        self._diagnostics = self.raw_publisher(DIAGNOSTICS, DIAGNOSTIC_ARRAY,
                                               qos_profiles.STATE)
        self.create_timer(diagnostics_period_s, self.publish_diagnostics)

    # -- parameters --------------------------------------------------------------------------
    def _declare_config(self, node_name: str, config_cls: type[C]) -> C:
        defaults = node_defaults(node_name)
        values: dict[str, Any] = {}
        for name in field_types(config_cls):
            if name not in defaults:
                raise ValueError(f'config/{node_name}.yaml has no parameter {name!r} '
                                 f'({config_cls.__name__} needs it)')
            default = defaults[name]
            descriptor = ParameterDescriptor(description=description(config_cls, name),
                                             dynamic_typing=True)
            # dynamic_typing: `-p rate:=2` arrives as an int for a float field, and [] has no
            # inferable type; build_config coerces and checks against the dataclass instead.
            value = self.declare_parameter(name, default, descriptor).value
            if value is None:
                # A params file's `[]` reaches rclpy untyped (PARAMETER_NOT_SET).
                value = default
            values[name] = list(value) if isinstance(value, (list, tuple)) else value
        self._refuse_unknown_overrides(config_cls)
        return build_config(config_cls, values)

    def _refuse_unknown_overrides(self, config_cls: type) -> None:
        """A `-p` or params-file name the node does not declare is a typo, not a no-op.

        rclpy keeps such overrides aside without a word (allow_undeclared_parameters is off):
        here they are refused by name, with the known ones. rclpy's own parameters
        (use_sim_time, ...) are declared by then; qos_overrides.* are rclpy's too.
        """
        overrides = getattr(self, '_parameter_overrides', None) or {}
        unknown = sorted(name for name in overrides if not self.has_parameter(name)
                         and not name.startswith('qos_overrides.'))
        if unknown:
            known = sorted(field_types(config_cls)) + sorted(
                name for name in self._parameters if name not in field_types(config_cls))
            raise ValueError(f'{config_cls.__name__}: unknown parameters {unknown} '
                             f'(known: {", ".join(known)})')

    # -- messages ----------------------------------------------------------------------------
    def raw_publisher(self, topic: str, msgtype: str,
                      qos: QoSProfile) -> Callable[[object], None]:
        """A publish(msg) for rosbags message objects of `msgtype`."""
        publisher = self.create_publisher(message_class(msgtype), topic, qos)

        def publish(msg: object) -> None:
            publisher.publish(messages.serialize(msg))
        publish.publisher = publisher
        return publish

    def raw_subscription(self, topic: str, msgtype: str, qos: QoSProfile,
                         callback: Callable[..., None], *, sent_ns: bool = False) -> object:
        """Subscribe with `callback(msg)` on rosbags message objects; bad input is rejected.

        sent_ns=True: `callback(msg, sent_ns)` with the DDS source timestamp (when the
        publisher sent it, ns; 0 when the middleware gives none).
        """
        def handle(raw: bytes, *extra: int) -> None:
            try:
                msg = messages.deserialize(raw, msgtype)
            except Exception as error:        # noqa: BLE001 - any decoding failure is bad input
                self.reject('undecodable', f'{topic}: cannot deserialize {msgtype}: {error}')
                return
            self.guarded(callback, msg, *extra, where=topic)

        def with_info(raw: bytes, info: dict) -> None:      # rclpy passes MessageInfo to a
            handle(raw, int((info or {}).get('source_timestamp') or 0))   # 2-argument callback
        on_raw = with_info if sent_ns else handle
        return self.create_subscription(message_class(msgtype), topic, on_raw, qos, raw=True)

    def emergency_stop_subscription(self, callback: Callable[[object], None]) -> None:
        """Subscribe the e-stop so that every publisher's reaches `callback(msg)` once.

        Three subscriptions (qos.EMERGENCY_STOP_SUBSCRIPTIONS: latched, reliable volatile,
        best effort) so that no publisher QoS is left unmatched; a sample that comes on two or
        three of them is passed once, a stale release refused (suite.estop).
        """
        msgtype = BOOL
        estops = EstopFilter()

        def on_raw(raw: bytes, info: dict) -> None:
            try:
                msg = messages.deserialize(raw, msgtype)
            except Exception as error:        # noqa: BLE001 - any decoding failure is bad input
                self.reject('undecodable', f'{EMERGENCY_STOP}: cannot deserialize {msgtype}: '
                            f'{error}')
                return
            sample = EstopSample(bool(msg.data), int(info.get('source_timestamp') or 0),
                                 int(info.get('publication_sequence_number') or 0))
            verdict = estops.verdict(sample)
            if verdict == COPY:
                self.health.count('estop_copies')       # the same sample on another QoS
            elif verdict != APPLY:
                self.reject(verdict, f'{EMERGENCY_STOP}: release published at '
                            f'{sample.source_ns} ns is older than the stop applied at '
                            f'{estops.last_stop_ns} ns: still stopped, publish the release '
                            'again')
            else:
                self.guarded(callback, msg, where=EMERGENCY_STOP)
        for profile in qos_profiles.EMERGENCY_STOP_SUBSCRIPTIONS:
            self.create_subscription(message_class(msgtype), EMERGENCY_STOP, on_raw, profile,
                                     raw=True)

    def process_on_input(self, process: Callable[[], None], *, where: str,
                         backstop_period_s: float) -> Callable[[], None]:
        """Run `process()` (guarded) right after the inputs that may give it work, and every
        backstop_period_s anyway; returns the `kick()` those inputs' callbacks call.

        Why not a fast timer: a 10 ms processing timer cost an idle node 11-12% of a core
        (rclpy rebuilds its wait set on each wake), so camera_ingest and the voxelizer idling
        beside the policy slowed its 2-thread forward by 15-30 ms on a 2-core machine; with a
        1 s timer they idled at 1%. kick() triggers a guard condition: the executor runs
        `process` after the subscription callbacks ready in the same wait, as the timer did.
        """
        def run() -> None:
            self.guarded(process, where=where)
        guard = self.create_guard_condition(run)
        self.create_timer(backstop_period_s, run)
        return guard.trigger

    def guarded(self, callback: Callable[..., None], *args: object, where: str = '') -> None:
        """Run a callback; rejections are counted, anything else is logged and counted."""
        try:
            callback(*args)
        except Rejected as rejected:
            self.reject(rejected.cause, f'{where}: {rejected}')
        except ValueError as error:
            self.reject('invalid', f'{where}: {error}')
        except Exception:                     # noqa: BLE001 - a node never dies on one input
            self.reject('internal_error', f'{where}: {traceback.format_exc()}')

    def reject(self, cause: str, text: str) -> None:
        """Count a rejected input and log it, at most once per cause every LOG_EVERY_S."""
        self.health.reject(cause)
        now = time.monotonic()
        if now - self._last_log.get(cause, -1e9) < LOG_EVERY_S:
            self._suppressed[cause] = self._suppressed.get(cause, 0) + 1
            return
        self._last_log[cause] = now
        more = self._suppressed.pop(cause, 0)
        suffix = f' (+{more} more of {cause!r} since the last log)' if more else ''
        self.get_logger().warning(f'rejected [{cause}] {text}{suffix}')

    def say_waiting(self, watch: InputWatch, now_s: float) -> None:
        """Log what the node waits for (suite.waiting, throttled there), then that it is over."""
        line = watch.report(now_s)
        if line is None:
            return
        if watch.waiting:
            self.get_logger().warning(line)
        else:
            self.get_logger().info(line)

    def publish_diagnostics(self) -> None:
        self._diagnostics(self.health.diagnostic_array(self.now_ns()))

    def now_ns(self) -> int:
        return int(self.get_clock().now().nanoseconds)

    def request_exit(self, code: int = 0) -> None:
        """Ask run_node to stop spinning and exit with `code` (e.g. all episodes done)."""
        self.exit_code = code


def run_node(factory: Callable[[], SuiteNode], args: list[str] | None = None) -> int:
    """main() of every node: init, spin until Ctrl-C / SIGTERM / request_exit, shut down in
    the order rclpy needs (executor, node, context), return the exit code.

    rclpy starts without its signal handlers: StopSignals turns the first Ctrl-C or SIGTERM
    into a flag this loop reads (at most one spin timeout later), so a stop never raises in
    the middle of a callback or of the clean-up (see ros/stop_signals.py for the measured race).
    From the end of spinning, the process has the factory's EXIT_BOUND_S seconds to exit
    (clean-up and interpreter exit) before SIGALRM's default action ends it (None: no bound,
    for a caller whose process goes on).
    """
    exit_bound_s = getattr(factory, 'EXIT_BOUND_S', EXIT_BOUND_S)
    keep_freed_memory()          # runtime.py: freed tensors stay in the process (hot paths)
    stop = StopSignals()
    stop.install()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    executor = SingleThreadedExecutor()
    code = 0
    try:
        node = factory()
        executor.add_node(node)
        while not stop.requested and rclpy.ok() and node.exit_code is None:
            executor.spin_once(timeout_sec=SPIN_TIMEOUT_S)
        code = node.exit_code or 0
        if stop.requested:
            node.get_logger().info(f'stopping on {stop.received[0]}')
    except StartupError as error:
        rclpy.logging.get_logger('gnfactor_ros').fatal(f'cannot start: {error}')
        code = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 0                 # a second Ctrl-C, or a context shut down from outside
    finally:
        stop.ignore()
        if exit_bound_s is not None:
            # Left armed through the interpreter's exit: a hang there is bounded too.
            signal.signal(signal.SIGALRM, signal.SIG_DFL)
            signal.alarm(max(1, math.ceil(exit_bound_s)))
        executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        stop.restore()           # a node run in-process (tests) leaves the handlers it found
    return code
