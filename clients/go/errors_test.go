package tether

import (
	"context"
	"errors"
	"fmt"
	"testing"
	"time"

	"google.golang.org/grpc/codes"
	"google.golang.org/grpc/status"
)

func TestErrorsMatchTheirSentinel(t *testing.T) {
	all := map[codes.Code]error{
		codes.Canceled: ErrCanceled, codes.Unknown: ErrUnknown, codes.InvalidArgument: ErrInvalidArgument,
		codes.DeadlineExceeded: ErrDeadlineExceeded, codes.NotFound: ErrNotFound,
		codes.AlreadyExists: ErrAlreadyExists, codes.PermissionDenied: ErrPermissionDenied,
		codes.ResourceExhausted: ErrResourceExhausted, codes.FailedPrecondition: ErrFailedPrecondition,
		codes.Aborted: ErrAborted, codes.OutOfRange: ErrOutOfRange, codes.Unimplemented: ErrUnimplemented,
		codes.Internal: ErrInternal, codes.Unavailable: ErrUnavailable, codes.DataLoss: ErrDataLoss,
		codes.Unauthenticated: ErrUnauthenticated,
	}
	for code, sentinel := range all {
		err := wrap("GetOperator", status.Error(code, "boom"))
		if !errors.Is(err, sentinel) {
			t.Errorf("%v: errors.Is(err, its sentinel) is false", code)
		}
		if Sentinel(code) != sentinel {
			t.Errorf("Sentinel(%v) is not %v", code, sentinel)
		}
		for other, s := range all {
			if other != code && errors.Is(err, s) {
				t.Errorf("%v matches the sentinel of %v", code, other)
			}
		}
		var e *Error
		if !errors.As(err, &e) || e.Code != code || e.Message != "boom" || e.Method != "GetOperator" {
			t.Errorf("%v: errors.As gave %+v", code, e)
		}
		if status.Code(err) != code || Code(err) != code {
			t.Errorf("%v: status.Code %v, Code %v", code, status.Code(err), Code(err))
		}
		// Still matches when wrapped again.
		if !errors.Is(fmt.Errorf("context: %w", err), sentinel) {
			t.Errorf("%v: lost through fmt.Errorf %%w", code)
		}
	}
	if Sentinel(codes.OK) != nil || wrap("X", nil) != nil || Code(nil) != codes.OK {
		t.Error("OK / nil handling")
	}
}

func TestErrorText(t *testing.T) {
	err := wrap("GetOperator", status.Error(codes.NotFound, `operator "alice" not found`))
	if got, want := err.Error(), `tether: GetOperator: NOT_FOUND: operator "alice" not found`; got != want {
		t.Errorf("Error() = %q, want %q", got, want)
	}
	if CodeName(codes.Canceled) != "CANCELLED" || CodeName(codes.InvalidArgument) != "INVALID_ARGUMENT" {
		t.Error("CodeName")
	}
}

func TestContextErrors(t *testing.T) {
	ctx, cancel := context.WithTimeout(context.Background(), time.Nanosecond)
	defer cancel()
	<-ctx.Done()
	err := wrap("StreamTargetPose", ctx.Err())
	if !errors.Is(err, ErrDeadlineExceeded) || !errors.Is(err, context.DeadlineExceeded) {
		t.Errorf("deadline: %v", err)
	}
	err = wrap("StreamTargetPose", status.Error(codes.DeadlineExceeded, "context deadline exceeded"))
	if !errors.Is(err, context.DeadlineExceeded) {
		t.Error("a DEADLINE_EXCEEDED status should match context.DeadlineExceeded")
	}
	err = wrap("X", context.Canceled)
	if !errors.Is(err, ErrCanceled) || !errors.Is(err, context.Canceled) || errors.Is(err, context.DeadlineExceeded) {
		t.Errorf("canceled: %v", err)
	}
	if Code(errors.New("other")) != codes.Unknown {
		t.Error("a plain error should be UNKNOWN")
	}
}

func TestBackoff(t *testing.T) {
	b := Backoff{Initial: 100 * time.Millisecond, Max: time.Second, Multiplier: 2}
	want := []time.Duration{100, 200, 400, 800, 1000, 1000}
	for i, w := range want {
		if got := b.Delay(i + 1); got != w*time.Millisecond {
			t.Errorf("Delay(%d) = %v, want %v", i+1, got, w*time.Millisecond)
		}
	}
	j := Backoff{Initial: 100 * time.Millisecond, Max: time.Second, Multiplier: 2, Jitter: 0.2}
	for i := 0; i < 100; i++ {
		d := j.Delay(2)
		if d < 160*time.Millisecond || d > 240*time.Millisecond {
			t.Fatalf("jittered Delay(2) = %v, want 200 ms ± 20 %%", d)
		}
	}
	if d := (Backoff{}).Delay(1); d < 80*time.Millisecond || d > 120*time.Millisecond {
		t.Errorf("zero Backoff: %v, want the default's 100 ms ± 20 %%", d)
	}
}

func TestRetryable(t *testing.T) {
	for _, c := range []codes.Code{codes.Unavailable, codes.ResourceExhausted, codes.Aborted, codes.Canceled} {
		if !Retryable(status.Error(c, "")) {
			t.Errorf("%v should be retryable", c)
		}
	}
	for _, c := range []codes.Code{codes.InvalidArgument, codes.NotFound, codes.Unauthenticated,
		codes.PermissionDenied, codes.Unimplemented, codes.DeadlineExceeded, codes.Internal} {
		if Retryable(status.Error(c, "")) {
			t.Errorf("%v should not be retryable", c)
		}
	}
}

func TestOperatorName(t *testing.T) {
	if OperatorName("alice") != "operators/alice" || OperatorName("operators/alice") != "operators/alice" {
		t.Error("OperatorName")
	}
	if OperatorID("operators/alice") != "alice" {
		t.Error("OperatorID")
	}
}
