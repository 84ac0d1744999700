package tether

import (
	"context"
	"errors"
	"fmt"

	"google.golang.org/grpc/codes"
	"google.golang.org/grpc/status"
)

// Error is what every call of this package returns when the call fails: the
// gRPC status code, the server's message and the method that failed.
//
// Test the code with errors.Is and the sentinels (errors.Is(err,
// tether.ErrNotFound)) or take the details with errors.As:
//
//	var e *tether.Error
//	if errors.As(err, &e) { log.Print(e.Code, e.Message) }
//
// An Error with code DeadlineExceeded also matches context.DeadlineExceeded
// and one with code Canceled matches context.Canceled. status.Code(err) and
// status.FromError(err) work on it too.
type Error struct {
	Code    codes.Code // the gRPC status code
	Message string     // the server's (or gRPC's) text, e.g. `operator "alice" not found`
	Method  string     // the RPC, e.g. "GetOperator"; "" when unknown
	status  *status.Status
	cause   error
}

func (e *Error) Error() string {
	if e.Method != "" {
		return fmt.Sprintf("tether: %s: %s: %s", e.Method, CodeName(e.Code), e.Message)
	}
	return fmt.Sprintf("tether: %s: %s", CodeName(e.Code), e.Message)
}

// Is reports whether target is the sentinel of e's code (ErrNotFound, ...),
// or context.DeadlineExceeded / context.Canceled for those codes.
func (e *Error) Is(target error) bool {
	switch t := target.(type) {
	case *codeError:
		return t.code == e.Code
	}
	switch target {
	case context.DeadlineExceeded:
		return e.Code == codes.DeadlineExceeded
	case context.Canceled:
		return e.Code == codes.Canceled
	}
	return false
}

// Unwrap returns the underlying error (the gRPC status error, or a context
// or local error), if any.
func (e *Error) Unwrap() error { return e.cause }

// GRPCStatus makes status.FromError and status.Code work on an *Error.
func (e *Error) GRPCStatus() *status.Status {
	if e.status != nil {
		return e.status
	}
	return status.New(e.Code, e.Message)
}

// codeError is the type of the sentinels: one per gRPC code.
type codeError struct{ code codes.Code }

func (c *codeError) Error() string { return "tether: " + CodeName(c.code) }

// Sentinels, one per gRPC status code, for errors.Is. The server's contract
// (docs/api.md, "Errors") uses InvalidArgument, NotFound, AlreadyExists,
// ResourceExhausted, Unavailable, DeadlineExceeded and Canceled.
var (
	ErrCanceled           error = &codeError{codes.Canceled}
	ErrUnknown            error = &codeError{codes.Unknown}
	ErrInvalidArgument    error = &codeError{codes.InvalidArgument}
	ErrDeadlineExceeded   error = &codeError{codes.DeadlineExceeded}
	ErrNotFound           error = &codeError{codes.NotFound}
	ErrAlreadyExists      error = &codeError{codes.AlreadyExists}
	ErrPermissionDenied   error = &codeError{codes.PermissionDenied}
	ErrResourceExhausted  error = &codeError{codes.ResourceExhausted}
	ErrFailedPrecondition error = &codeError{codes.FailedPrecondition}
	ErrAborted            error = &codeError{codes.Aborted}
	ErrOutOfRange         error = &codeError{codes.OutOfRange}
	ErrUnimplemented      error = &codeError{codes.Unimplemented}
	ErrInternal           error = &codeError{codes.Internal}
	ErrUnavailable        error = &codeError{codes.Unavailable}
	ErrDataLoss           error = &codeError{codes.DataLoss}
	ErrUnauthenticated    error = &codeError{codes.Unauthenticated}
)

// Sentinel returns the sentinel error of a code (ErrNotFound for
// codes.NotFound, ...), nil for codes.OK.
func Sentinel(code codes.Code) error {
	if code == codes.OK {
		return nil
	}
	for _, s := range []error{ErrCanceled, ErrUnknown, ErrInvalidArgument, ErrDeadlineExceeded,
		ErrNotFound, ErrAlreadyExists, ErrPermissionDenied, ErrResourceExhausted,
		ErrFailedPrecondition, ErrAborted, ErrOutOfRange, ErrUnimplemented, ErrInternal,
		ErrUnavailable, ErrDataLoss, ErrUnauthenticated} {
		if s.(*codeError).code == code {
			return s
		}
	}
	return &codeError{code}
}

var codeNames = map[codes.Code]string{
	codes.OK:                 "OK",
	codes.Canceled:           "CANCELLED",
	codes.Unknown:            "UNKNOWN",
	codes.InvalidArgument:    "INVALID_ARGUMENT",
	codes.DeadlineExceeded:   "DEADLINE_EXCEEDED",
	codes.NotFound:           "NOT_FOUND",
	codes.AlreadyExists:      "ALREADY_EXISTS",
	codes.PermissionDenied:   "PERMISSION_DENIED",
	codes.ResourceExhausted:  "RESOURCE_EXHAUSTED",
	codes.FailedPrecondition: "FAILED_PRECONDITION",
	codes.Aborted:            "ABORTED",
	codes.OutOfRange:         "OUT_OF_RANGE",
	codes.Unimplemented:      "UNIMPLEMENTED",
	codes.Internal:           "INTERNAL",
	codes.Unavailable:        "UNAVAILABLE",
	codes.DataLoss:           "DATA_LOSS",
	codes.Unauthenticated:    "UNAUTHENTICATED",
}

// CodeName is the canonical name of a gRPC code, as in the gRPC spec and
// other languages: "NOT_FOUND", "INVALID_ARGUMENT", "CANCELLED", ...
func CodeName(code codes.Code) string {
	if n, ok := codeNames[code]; ok {
		return n
	}
	return fmt.Sprintf("CODE(%d)", uint32(code))
}

// Code is the gRPC code of err: codes.OK for nil, the code of an *Error or
// gRPC status error, codes.DeadlineExceeded / codes.Canceled for the context
// errors and codes.Unknown for anything else.
func Code(err error) codes.Code {
	if err == nil {
		return codes.OK
	}
	var e *Error
	if errors.As(err, &e) {
		return e.Code
	}
	if s, ok := status.FromError(err); ok {
		return s.Code()
	}
	switch {
	case errors.Is(err, context.DeadlineExceeded):
		return codes.DeadlineExceeded
	case errors.Is(err, context.Canceled):
		return codes.Canceled
	}
	return codes.Unknown
}

// wrap turns what a gRPC call returned into an *Error (nil stays nil).
func wrap(method string, err error) error {
	if err == nil {
		return nil
	}
	var e *Error
	if errors.As(err, &e) {
		if e.Method == "" {
			c := *e
			c.Method = method
			return &c
		}
		return e
	}
	if s, ok := status.FromError(err); ok {
		return &Error{Code: s.Code(), Message: s.Message(), Method: method, status: s, cause: err}
	}
	return &Error{Code: Code(err), Message: err.Error(), Method: method, cause: err}
}
