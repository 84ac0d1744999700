"""Server streams: Stream (one call) and ReconnectingStream (resubscribes with
exponential backoff when the server goes away), and the Backoff policy.

Both are iterators of the stream's messages with the same interface: iterate,
cancel() (from any thread; iteration then simply stops), or use as a context
manager. Errors are raised as tether_client.TetherError subclasses.
"""

import random
import threading
import time

import grpc

from . import errors


class Backoff:
    """Exponential backoff between reconnect attempts.

    The n-th consecutive retry (n = 1, 2, ...) waits
    min(max_s, initial_s * multiplier**(n-1)), randomised by +-jitter (a
    fraction). max_attempts bounds the consecutive failed retries (None: retry
    for ever); a received message resets the count. `retry_codes` are the
    gRPC status codes that trigger a reconnect. The default: UNAVAILABLE (a
    server shutting down, restarting or unreachable) and CANCELLED when this
    client did not cancel (gRPC cancels a call that reaches a server in the
    middle of shutting down).
    """

    def __init__(self, initial_s=0.1, max_s=5.0, multiplier=2.0, jitter=0.2, max_attempts=None,
                 retry_codes=(grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.CANCELLED)):
        if initial_s <= 0 or max_s < initial_s or multiplier < 1 or not 0 <= jitter < 1:
            raise ValueError("Backoff: need 0 < initial_s <= max_s, multiplier >= 1, "
                             "0 <= jitter < 1")
        if max_attempts is not None and max_attempts < 0:
            raise ValueError("Backoff: max_attempts must be >= 0 or None")
        self.initial_s = float(initial_s)
        self.max_s = float(max_s)
        self.multiplier = float(multiplier)
        self.jitter = float(jitter)
        self.max_attempts = max_attempts
        self.retry_codes = frozenset(retry_codes)

    def delay_s(self, attempt):
        """Seconds to wait before retry number `attempt` (1-based)."""
        base = min(self.max_s, self.initial_s * self.multiplier ** (attempt - 1))
        if self.jitter:
            base *= 1.0 + random.uniform(-self.jitter, self.jitter)
        return min(self.max_s, base)

    def channel_options(self):
        """gRPC channel arguments that make the channel's own reconnection
        follow this policy (otherwise gRPC waits up to 120 s between
        connection attempts and a resubscription fails fast meanwhile)."""
        return [
            ("grpc.initial_reconnect_backoff_ms", max(1, int(self.initial_s * 1000))),
            ("grpc.min_reconnect_backoff_ms", max(1, int(self.initial_s * 1000))),
            ("grpc.max_reconnect_backoff_ms", max(1, int(self.max_s * 1000))),
        ]

    def __repr__(self):
        return (f"Backoff(initial_s={self.initial_s}, max_s={self.max_s}, "
                f"multiplier={self.multiplier}, jitter={self.jitter}, "
                f"max_attempts={self.max_attempts})")


class Stream:
    """One server-streaming call: iterate it for messages; cancel() ends it.

    Iteration raises TetherError when the server ends the stream with an error
    (e.g. Unavailable on shutdown) and simply stops after cancel().
    """

    def __init__(self, call, method):
        self._call = call
        self._method = method
        self._cancelled = False

    def __iter__(self):
        return self

    def __next__(self):
        try:
            return next(self._call)
        except grpc.RpcError as e:
            if self._cancelled and e.code() == grpc.StatusCode.CANCELLED:
                raise StopIteration from None
            raise errors.from_rpc_error(e, self._method) from None

    @property
    def cancelled(self):
        return self._cancelled

    def cancel(self):
        self._cancelled = True
        self._call.cancel()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.cancel()
        return False


class ReconnectingStream:
    """A server stream that reopens itself (resubscribes with the same
    request) when it fails with one of backoff.retry_codes, waiting
    backoff.delay_s(n) before the n-th consecutive attempt.

    `open_call(timeout_s)` starts one call (timeout_s: the remaining overall
    deadline, or None). `deadline_s` bounds the whole stream, reconnections
    included. `on_reconnect(attempt, error, delay_s)` is called before each
    wait (error: the TetherError that ended the previous call). With
    `channel` (the calls' grpc.Channel), a wait ends early when the channel
    becomes READY again after having lost its connection.

    Attributes: `reconnects` (calls opened after the first), `last_error`.
    A resubscribed StreamTargetPose may restart its `sequence` (a restarted
    server counts from 1 again); StreamTracks starts again with a snapshot.
    """

    def __init__(self, open_call, method, backoff=None, deadline_s=None, on_reconnect=None,
                 channel=None):
        self._open_call = open_call
        self._channel = channel
        self._method = method
        self._backoff = backoff or Backoff()
        self._deadline = None if deadline_s is None else time.monotonic() + deadline_s
        self._on_reconnect = on_reconnect
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._cancelled = False
        self._call = None
        self._attempt = 0       # consecutive failed attempts since the last message
        self._opened = 0
        self.reconnects = 0
        self.last_error = None

    def __iter__(self):
        return self

    def _remaining_s(self):
        if self._deadline is None:
            return None
        return self._deadline - time.monotonic()

    def _open(self):
        remaining = self._remaining_s()
        if remaining is not None and remaining <= 0:
            raise errors.DeadlineExceeded(grpc.StatusCode.DEADLINE_EXCEEDED,
                                          "deadline exceeded", self._method)
        with self._lock:
            if self._cancelled:
                raise StopIteration
            self._call = self._open_call(remaining)
            if self._opened:
                self.reconnects += 1
            self._opened += 1

    def __next__(self):
        while True:
            if self._cancelled:
                raise StopIteration
            if self._call is None:
                self._open()
            try:
                message = next(self._call)
            except StopIteration:
                # The server ended the stream normally: so does this one.
                raise
            except grpc.RpcError as e:
                if self._cancelled:
                    raise StopIteration from None
                error = errors.from_rpc_error(e, self._method)
                self._retry_or_raise(error)
                continue
            self._attempt = 0
            return message

    def _retry_or_raise(self, error):
        self._call = None
        self.last_error = error
        if error.code not in self._backoff.retry_codes:
            raise error
        self._attempt += 1
        limit = self._backoff.max_attempts
        if limit is not None and self._attempt > limit:
            raise error
        delay = self._backoff.delay_s(self._attempt)
        remaining = self._remaining_s()
        if remaining is not None:
            if remaining <= 0:
                raise errors.DeadlineExceeded(
                    grpc.StatusCode.DEADLINE_EXCEEDED,
                    f"deadline exceeded while reconnecting (last error {error.code.name}: "
                    f"{error.message})", self._method)
            delay = min(delay, remaining)
        if self._on_reconnect is not None:
            self._on_reconnect(self._attempt, error, delay)
        self._wait(delay)
        if self._cancelled:
            raise StopIteration

    def _wait(self, delay):
        """Sleeps `delay` s, less if cancelled or the channel reconnects."""
        self._wake.clear()
        if self._cancelled:
            return
        watch = None
        if self._channel is not None:
            lost = [False]

            def watch(state):
                if state != grpc.ChannelConnectivity.READY:
                    lost[0] = True
                elif lost[0]:
                    self._wake.set()
            try:
                self._channel.subscribe(watch, try_to_connect=False)
            except Exception:  # noqa: BLE001 - a channel without connectivity: just sleep
                watch = None
        try:
            self._wake.wait(delay)
        finally:
            if watch is not None:
                self._channel.unsubscribe(watch)

    @property
    def cancelled(self):
        return self._cancelled

    def cancel(self):
        with self._lock:
            self._cancelled = True
            call = self._call
        self._wake.set()  # ends a wait between attempts
        if call is not None:
            call.cancel()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.cancel()
        return False
