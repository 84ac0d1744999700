package tether

import (
	"context"
	"errors"
	"fmt"
	"io"
	"math"
	"math/rand"
	"sync/atomic"
	"time"

	"google.golang.org/grpc/codes"

	"tether.dev/tether/clients/go/tetherpb"
)

// Backoff is the wait before each resubscribe of a stream: Initial after the
// first failure, times Multiplier after each further one, at most Max, each
// randomised by ±Jitter (a fraction). A stream that delivered a message
// starts again from Initial.
type Backoff struct {
	Initial    time.Duration
	Max        time.Duration
	Multiplier float64
	Jitter     float64
}

// DefaultBackoff: 100 ms, 200 ms, 400 ms, ... up to 5 s, ±20 %.
var DefaultBackoff = Backoff{Initial: 100 * time.Millisecond, Max: 5 * time.Second, Multiplier: 2, Jitter: 0.2}

func (b Backoff) normalized() Backoff {
	if b.Initial <= 0 {
		b.Initial = DefaultBackoff.Initial
	}
	if b.Max < b.Initial {
		b.Max = b.Initial
		if DefaultBackoff.Max > b.Max {
			b.Max = DefaultBackoff.Max
		}
	}
	if b.Multiplier < 1 {
		b.Multiplier = DefaultBackoff.Multiplier
	}
	if b.Jitter < 0 || b.Jitter > 1 {
		b.Jitter = DefaultBackoff.Jitter
	}
	return b
}

// Delay is the wait before retry number attempt (1, 2, ...), jitter included.
func (b Backoff) Delay(attempt int) time.Duration {
	b = b.normalized()
	if attempt < 1 {
		attempt = 1
	}
	d := float64(b.Initial) * math.Pow(b.Multiplier, float64(attempt-1))
	if d > float64(b.Max) {
		d = float64(b.Max)
	}
	if b.Jitter > 0 {
		d *= 1 + b.Jitter*(2*rand.Float64()-1)
	}
	return time.Duration(d)
}

// Stop, returned by a stream callback, ends the stream without an error.
var Stop = errors.New("tether: stop the stream")

// Retryable is the default StreamOptions.Retry: the stream is resubscribed
// after UNAVAILABLE (server unreachable, restarting or shutting down, stream
// ended or stalled), RESOURCE_EXHAUSTED (too many streams, for now), ABORTED
// and CANCELLED (the stream loop only sees a CANCELLED its own context did
// not cause: what a server cancelling calls at shutdown sends); any other
// error ends it.
func Retryable(err error) bool {
	switch Code(err) {
	case codes.Unavailable, codes.ResourceExhausted, codes.Aborted, codes.Canceled:
		return true
	}
	return false
}

// StreamOptions configures WatchTargetPose, TargetPoses, WatchTracks and Tracks.
type StreamOptions struct {
	// MaxRateHz bounds the rate [Hz] (0 = every update); the server skips
	// poses, so the sequence has gaps.
	MaxRateHz float64
	// IncludeSources adds the per-sensor estimates (target pose only).
	IncludeSources bool
	// NoReconnect ends the stream at its first error instead of resubscribing.
	NoReconnect bool
	// Backoff between resubscribes; nil = the client's (WithBackoff).
	Backoff *Backoff
	// Retry says whether an error is worth a resubscribe; nil = Retryable.
	Retry func(error) bool
	// MaxAttempts, when positive, bounds the resubscribes in a row that bring
	// no message: after that many, the last error is returned.
	MaxAttempts int
	// StallTimeout, when positive, treats a stream without a message for that
	// long as broken (UNAVAILABLE) and resubscribes. The pose stream sends at
	// sensor rate and the tracks stream a heartbeat every second.
	StallTimeout time.Duration
	// OnReconnect, when set, is called (on the stream's goroutine) before
	// each wait to resubscribe.
	OnReconnect func(ReconnectEvent)
}

// ReconnectEvent tells why a stream is being resubscribed.
type ReconnectEvent struct {
	Attempt int           // 1 for the first retry since the last message, then 2, ...
	Err     error         // why the stream ended or failed to open (an *Error)
	Delay   time.Duration // the wait before subscribing again
}

// WatchTargetPose streams the followed operator's pose, calling fn for every
// pose, and resubscribes (with backoff) when the stream breaks: the server
// restarts, the network drops, the server shuts down. After a reconnect the
// sequence may start over (a restarted server counts from 1).
//
// It returns nil when fn returns Stop, fn's error when it returns another
// one, or an *Error: the context's end (ErrCanceled / ErrDeadlineExceeded,
// which also match context.Canceled / context.DeadlineExceeded) or a
// non-retryable failure such as ErrInvalidArgument for a bad MaxRateHz.
func (c *Client) WatchTargetPose(ctx context.Context, opts StreamOptions, fn func(*tetherpb.TargetPose) error) error {
	req := &tetherpb.StreamTargetPoseRequest{MaxRateHz: opts.MaxRateHz, IncludeSources: opts.IncludeSources}
	return watch(ctx, c, "StreamTargetPose", opts, func(ctx context.Context) (func() (*tetherpb.TargetPose, error), error) {
		s, err := c.rpc.StreamTargetPose(ctx, req)
		if err != nil {
			return nil, err
		}
		return s.Recv, nil
	}, fn)
}

// WatchTracks is WatchTargetPose for StreamTracks: a snapshot, then updates
// and heartbeats; after each resubscribe a fresh snapshot comes first.
func (c *Client) WatchTracks(ctx context.Context, opts StreamOptions, fn func(*tetherpb.StreamTracksResponse) error) error {
	req := &tetherpb.StreamTracksRequest{MaxRateHz: opts.MaxRateHz}
	return watch(ctx, c, "StreamTracks", opts, func(ctx context.Context) (func() (*tetherpb.StreamTracksResponse, error), error) {
		s, err := c.rpc.StreamTracks(ctx, req)
		if err != nil {
			return nil, err
		}
		return s.Recv, nil
	}, fn)
}

// Subscription is a stream as a channel: receive from C until it is closed,
// then Err says why (nil after Cancel or Stop-like ends).
type Subscription[T any] struct {
	C      <-chan *T
	cancel context.CancelFunc
	done   chan struct{}
	err    error
}

// Cancel ends the subscription; C is closed soon after.
func (s *Subscription[T]) Cancel() { s.cancel() }

// Err waits until C is closed and returns why: nil after Cancel, else what
// WatchTargetPose would have returned (the context's end, a non-retryable error).
func (s *Subscription[T]) Err() error {
	<-s.done
	return s.err
}

// TargetPoses is WatchTargetPose as a channel. The channel is unbuffered: a
// slow reader gets the newest pose when it reads again (the server keeps
// only the newest per subscriber), never a backlog.
func (c *Client) TargetPoses(ctx context.Context, opts StreamOptions) *Subscription[tetherpb.TargetPose] {
	return subscribe(ctx, func(ctx context.Context, fn func(*tetherpb.TargetPose) error) error {
		return c.WatchTargetPose(ctx, opts, fn)
	})
}

// Tracks is WatchTracks as a channel.
func (c *Client) Tracks(ctx context.Context, opts StreamOptions) *Subscription[tetherpb.StreamTracksResponse] {
	return subscribe(ctx, func(ctx context.Context, fn func(*tetherpb.StreamTracksResponse) error) error {
		return c.WatchTracks(ctx, opts, fn)
	})
}

func subscribe[T any](ctx context.Context, run func(context.Context, func(*T) error) error) *Subscription[T] {
	ctx, cancel := context.WithCancel(ctx)
	ch := make(chan *T)
	s := &Subscription[T]{C: ch, cancel: cancel, done: make(chan struct{})}
	var cancelledByUs atomic.Bool
	s.cancel = func() { cancelledByUs.Store(true); cancel() }
	go func() {
		defer close(s.done)
		defer close(ch)
		err := run(ctx, func(m *T) error {
			select {
			case ch <- m:
				return nil
			case <-ctx.Done():
				return Stop
			}
		})
		if cancelledByUs.Load() && (err == nil || errors.Is(err, context.Canceled)) {
			err = nil
		}
		s.err = err
	}()
	return s
}

// callbackError carries the callback's own error out of the loop.
type callbackError struct{ err error }

func (e callbackError) Error() string { return e.err.Error() }

// watch is the resubscribe loop behind every stream.
func watch[T any](ctx context.Context, c *Client, method string, opts StreamOptions,
	open func(context.Context) (func() (*T, error), error), fn func(*T) error) error {
	b := c.backoff
	if opts.Backoff != nil {
		b = *opts.Backoff
	}
	b = b.normalized()
	retry := opts.Retry
	if retry == nil {
		retry = Retryable
	}
	attempt := 0
	for {
		got, err := streamOnce(ctx, method, opts.StallTimeout, open, fn)
		var cb callbackError
		if errors.As(err, &cb) {
			if errors.Is(cb.err, Stop) {
				return nil
			}
			return cb.err
		}
		if ctx.Err() != nil {
			return wrap(method, ctx.Err())
		}
		if got {
			attempt = 0
		}
		if opts.NoReconnect || !retry(err) {
			return err
		}
		if opts.MaxAttempts > 0 && attempt >= opts.MaxAttempts {
			return err
		}
		// Let gRPC reconnect now rather than after its own backoff.
		c.conn.ResetConnectBackoff()
		attempt++
		delay := b.Delay(attempt)
		if opts.OnReconnect != nil {
			opts.OnReconnect(ReconnectEvent{Attempt: attempt, Err: err, Delay: delay})
		}
		t := time.NewTimer(delay)
		select {
		case <-ctx.Done():
			t.Stop()
			return wrap(method, ctx.Err())
		case <-t.C:
		}
	}
}

// streamOnce runs one subscription until it fails; got says whether any
// message arrived.
func streamOnce[T any](ctx context.Context, method string, stall time.Duration,
	open func(context.Context) (func() (*T, error), error), fn func(*T) error) (got bool, err error) {
	ctx, cancel := context.WithCancel(ctx)
	defer cancel()
	recv, err := open(ctx)
	if err != nil {
		return false, wrap(method, err)
	}
	var stalled atomic.Bool
	var timer *time.Timer
	if stall > 0 {
		timer = time.AfterFunc(stall, func() { stalled.Store(true); cancel() })
		defer timer.Stop()
	}
	for {
		m, err := recv()
		if err != nil {
			if stalled.Load() && Code(err) == codes.Canceled {
				return got, &Error{Code: codes.Unavailable, Method: method,
					Message: fmt.Sprintf("no message for %v (stalled)", stall)}
			}
			if errors.Is(err, io.EOF) {
				return got, &Error{Code: codes.Unavailable, Method: method, Message: "the server ended the stream"}
			}
			return got, wrap(method, err)
		}
		got = true
		if timer != nil {
			timer.Stop()
		}
		if err := fn(m); err != nil {
			return got, callbackError{err}
		}
		if timer != nil {
			timer.Reset(stall)
		}
	}
}
