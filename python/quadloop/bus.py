"""Joining a run's iceoryx2 from Python (docs/bridge.md, sections 1-4): the
configuration, the services, the run control and the supervisor watch.

Needs the `iceoryx2` package from PyPI, the version the Rust side links (0.10.0).
"""

import ctypes
import os
import select
import time
from pathlib import Path

import iceoryx2 as iox2

from . import frames

EVENT_DATA = iox2.EventId.new(1)
EVENT_NOTIFIER_DROPPED = 3
EVENT_NOTIFIER_DEAD = 4
EVENT_RUN_CONTROL = 5


class BusError(Exception):
    """Joining or opening failed; the message says what and why."""


def state_folder():
    """`$QUADLOOP_STATE_DIR`, else `/tmp/quadloop-<euid>/` (docs/threat-model.md)."""
    return Path(os.environ.get("QUADLOOP_STATE_DIR") or f"/tmp/quadloop-{os.geteuid()}")


def owner_pid_file(run_id):
    return state_folder() / run_id / "owner.pid"


def iceoryx_config(run_id):
    """iceoryx2's default configuration with the run's prefix and root, nothing else."""
    config = iox2.config.default()
    config.global_cfg.prefix = iox2.FileName.new(f"ql_{run_id}_")
    config.global_cfg.root_path = iox2.Path.new(f"{state_folder() / run_id}/")
    return config


def service_name(run_id, topic):
    return iox2.ServiceName.new(f"quadloop/{run_id}/{topic}")


class Bus:
    """One node in the run `run_id`; opens the supervisor's services, never creates one."""

    def __init__(self, run_id, node_name):
        if not owner_pid_file(run_id).is_file():
            raise BusError(
                f"run {run_id} has no {owner_pid_file(run_id)}: no supervisor claimed it "
                "(start this process with the flags the supervisor prints)"
            )
        self.run_id = run_id
        iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
        self.node = (
            iox2.NodeBuilder.new()
            .name(iox2.NodeName.new(node_name))
            .config(iceoryx_config(run_id))
            .create(iox2.ServiceType.Ipc)
        )

    def _open(self, topic, frame):
        try:
            return self.node.service_builder(service_name(self.run_id, topic)).publish_subscribe(frame).open()
        except iox2.PublishSubscribeOpenError as e:
            raise BusError(
                f"cannot open quadloop/{self.run_id}/{topic} as {frames.type_name(frame)} "
                f"({ctypes.sizeof(frame)} bytes): {e!r}; IncompatibleTypes means this "
                "process's frame layout differs from the run's (docs/frames.md, Layout fingerprints)"
            ) from e

    def _event(self, topic):
        try:
            return self.node.service_builder(service_name(self.run_id, topic)).event().open()
        except iox2.EventOpenError as e:
            raise BusError(f"cannot open the event service quadloop/{self.run_id}/{topic}: {e!r}") from e

    def output(self, topic, frame, notify=True):
        """A publisher, and its notifier (event id 1) unless `notify` is false."""
        try:
            publisher = self._open(topic, frame).publisher_builder().create()
        except iox2.PublisherCreateError as e:
            raise BusError(
                f"service quadloop/{self.run_id}/{topic} refused a publisher ({e!r}): "
                "it admits one, so another process plays this role in the run"
            ) from e
        notifier = self._event(topic).notifier_builder().default_event_id(EVENT_DATA).create() if notify else None
        return Output(publisher, notifier)

    def input(self, topic, frame, listen=True):
        """A subscriber, and a listener on the topic's event service if `listen`."""
        subscriber = self._open(topic, frame).subscriber_builder().buffer_size(64).create()
        if not listen:
            return Input(subscriber, None, None, frame)
        event = self._event(topic)
        before = _socket_fds()
        listener = event.listener_builder().create()
        created = _socket_fds() - before
        if len(created) != 1:
            raise BusError(
                f"the listener on quadloop/{self.run_id}/{topic} opened {len(created)} sockets, "
                "expected 1 (iceoryx2 0.10 on Linux: one unix datagram socket per listener); "
                "cannot sleep on it"
            )
        return Input(subscriber, listener, created.pop(), frame)


def _socket_fds():
    """This process's open socket descriptors (/proc/self/fd)."""
    fds = set()
    for entry in os.listdir("/proc/self/fd"):
        try:
            if os.readlink(f"/proc/self/fd/{entry}").startswith("socket:"):
                fds.add(int(entry))
        except OSError:
            pass  # the descriptor os.listdir itself used, closed by now
    return fds


class Output:
    def __init__(self, publisher, notifier):
        self.publisher = publisher
        self.notifier = notifier
        self.sent = 0

    def publish(self, frame):
        """Sends a copy, stamped with CLOCK_MONOTONIC just before, and notifies."""
        frame.header.publish_time_ns = time.monotonic_ns()
        self.publisher.send_copy(frame)
        self.sent += 1
        if self.notifier is not None:
            # A realtime event service has a deadline (the failsafe silence): a notify
            # after a longer gap reports MissedDeadline, but was delivered.
            try:
                self.notifier.notify()
            except iox2.NotifierNotifyError:
                pass


class Input:
    """A subscriber and, with `listen`, the listener of the topic's event service and
    that listener's socket, to sleep on.

    Why the socket: iceoryx2's Python `Listener` does not expose its file descriptor,
    and its timed waits round up to the kernel's timer (measured here: `WaitSet` wakes
    after 1.08 ms for a 0.1 ms timeout, `Listener.timed_wait` after 8 ms), longer than a
    1 kHz loop's period. On Linux iceoryx2 0.10's listener is one unix datagram socket,
    which `Bus.input` finds as the one socket its creation opened; `select` on it
    sleeps with the kernel's high-resolution timers, as the Rust processes' `ppoll` on
    their listener's descriptor does.
    """

    def __init__(self, subscriber, listener, fd, frame):
        self.subscriber = subscriber
        self.listener = listener
        self.fd = fd
        self.frame = frame

    def wait_until(self, deadline_ns):
        """Sleeps until an event arrives or CLOCK_MONOTONIC reads `deadline_ns`; then
        returns the event ids that arrived (empty on the deadline), without blocking."""
        remaining = deadline_ns - time.monotonic_ns()
        if remaining > 0:
            select.select([self.fd], [], [], remaining / 1e9)
        return self.events()

    def receive(self):
        """The next frame, copied out of shared memory (the sample is released), or None."""
        sample = self.subscriber.receive()
        if sample is None:
            return None
        copy = self.frame.from_buffer_copy(ctypes.string_at(sample.payload_ptr, ctypes.sizeof(self.frame)))
        sample.delete()
        return copy

    def events(self):
        """The event ids that arrived since the last call, without blocking."""
        if self.listener is None:
            return []
        return [e.id.as_value for e in self.listener.try_wait()]


def sleep_until(deadline_ns):
    """Sleeps until CLOCK_MONOTONIC reads `deadline_ns` (time.sleep is clock_nanosleep)."""
    remaining = deadline_ns - time.monotonic_ns()
    if remaining > 0:
        time.sleep(remaining / 1e9)


RUN_COMMANDS = (frames.RUN_ARM, frames.RUN_RUN, frames.RUN_STOP, frames.RUN_FAILSAFE)


class RunControl:
    """The supervisor's run commands (control frames) and its liveness."""

    def __init__(self, bus):
        self.input = bus.input("control", frames.ControlFrame, listen=False)
        self.counters = frames.FrameCounters()
        self.last = None
        self.parent = os.getppid()
        self.owner_file = owner_pid_file(bus.run_id)

    def poll(self):
        """The newest run command accepted since the last call, or None."""
        newest = None
        while (frame := self.input.receive()) is not None:
            if frame.command not in RUN_COMMANDS:
                self.counters.reject("bad_shape")
            elif self.counters.check(frame, []):
                newest = frame.command
        if newest is not None:
            self.last = newest
        return newest

    def wait_for_run(self, wake, timeout_s):
        """Waits for `run`, sleeping on `wake` (this process's input, whose event
        service carries the go as event id 5), and reading `control` on every wake-up
        and at least every 10 ms; returns the command that came (`run`, `stop` or
        `failsafe`)."""
        deadline = time.monotonic_ns() + int(timeout_s * 1e9)
        while time.monotonic_ns() < deadline:
            command = self.poll()
            if command in (frames.RUN_RUN, frames.RUN_STOP, frames.RUN_FAILSAFE):
                return command
            wake.wait_until(min(deadline, time.monotonic_ns() + 10_000_000))
        raise BusError(f"no run command from the supervisor within {timeout_s} s")

    def supervisor_alive(self):
        """False once the supervisor is gone (bridge.md, A supervisor that is gone)."""
        if os.getppid() != self.parent:
            return False
        try:
            pid = int(self.owner_file.read_text().split()[0])
            os.kill(pid, 0)
            return True
        except (OSError, ValueError, IndexError):
            return False
