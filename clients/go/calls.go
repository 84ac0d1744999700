package tether

import (
	"context"
	"errors"
	"io"
	"strings"
	"time"

	"google.golang.org/grpc/codes"

	"tether.dev/tether/clients/go/tetherpb"
)

// OperatorPrefix starts every operator resource name.
const OperatorPrefix = "operators/"

// OperatorName is the resource name of an operator id: "alice" ->
// "operators/alice" (a name that already has the prefix is returned as is).
// The calls below take resource names and pass them on unchanged, so the
// server validates them (a bare id is INVALID_ARGUMENT there).
func OperatorName(id string) string {
	if strings.HasPrefix(id, OperatorPrefix) {
		return id
	}
	return OperatorPrefix + id
}

// OperatorID is the id in a resource name: "operators/alice" -> "alice".
func OperatorID(name string) string { return strings.TrimPrefix(name, OperatorPrefix) }

// ---------------------------------------------------------------- Operators

// CreateOperator creates "operators/{id}" (id: 1-63 characters of [a-z0-9-]
// starting with a letter; displayName: 1-128 characters). ErrAlreadyExists
// when the id is taken, ErrInvalidArgument naming the field when malformed.
func (c *Client) CreateOperator(ctx context.Context, id, displayName string) (*tetherpb.Operator, error) {
	return unary(c, ctx, "CreateOperator", c.rpc.CreateOperator, &tetherpb.CreateOperatorRequest{
		OperatorId: id, Operator: &tetherpb.Operator{DisplayName: displayName}})
}

// GetOperator returns the operator with this resource name
// ("operators/alice"); ErrNotFound when there is none.
func (c *Client) GetOperator(ctx context.Context, name string) (*tetherpb.Operator, error) {
	return unary(c, ctx, "GetOperator", c.rpc.GetOperator, &tetherpb.GetOperatorRequest{Name: name})
}

// ListOperators returns one page (pageSize 0 = the server's default, 100;
// at most 1000). Pass the response's NextPageToken back as pageToken until
// it is "".
func (c *Client) ListOperators(ctx context.Context, pageSize int32, pageToken string) (*tetherpb.ListOperatorsResponse, error) {
	return unary(c, ctx, "ListOperators", c.rpc.ListOperators, &tetherpb.ListOperatorsRequest{
		PageSize: pageSize, PageToken: pageToken})
}

// AllOperators follows the page tokens and returns every operator, asking
// for pageSize per call (0 = the server's default); each page is one call
// with its own deadline.
func (c *Client) AllOperators(ctx context.Context, pageSize int32) ([]*tetherpb.Operator, error) {
	var all []*tetherpb.Operator
	token := ""
	for {
		page, err := c.ListOperators(ctx, pageSize, token)
		if err != nil {
			return all, err
		}
		all = append(all, page.Operators...)
		if page.NextPageToken == "" {
			return all, nil
		}
		token = page.NextPageToken
	}
}

// DeleteOperator erases the operator and every biometric template of theirs
// (and clears the target if they were followed); ErrNotFound when unknown.
func (c *Client) DeleteOperator(ctx context.Context, name string) error {
	_, err := unary(c, ctx, "DeleteOperator", c.rpc.DeleteOperator, &tetherpb.DeleteOperatorRequest{Name: name})
	return err
}

// ---------------------------------------------------------------- Enrollment and identity

// UploadEnrollmentImages enrolls the operator from photos (JPEG or PNG, one
// face each): all or nothing; a bad photo fails the call with
// ErrInvalidArgument naming the message ("message 2: image: ..."). Returns
// the operator with its template counts. It is one call, under one deadline.
func (c *Client) UploadEnrollmentImages(ctx context.Context, name string, images [][]byte) (*tetherpb.Operator, error) {
	const method = "UploadEnrollmentImages"
	ctx, cancel := c.unaryContext(ctx)
	defer cancel()
	stream, err := c.rpc.UploadEnrollmentImages(ctx)
	if err != nil {
		return nil, wrap(method, err)
	}
	send := func(r *tetherpb.UploadEnrollmentImagesRequest) error {
		if err := stream.Send(r); err != nil {
			if errors.Is(err, io.EOF) {
				// The server ended the call early: its status says why.
				_, err = stream.CloseAndRecv()
			}
			return wrap(method, err)
		}
		return nil
	}
	if err := send(&tetherpb.UploadEnrollmentImagesRequest{
		Content: &tetherpb.UploadEnrollmentImagesRequest_Name{Name: name}}); err != nil {
		return nil, err
	}
	for _, img := range images {
		if err := send(&tetherpb.UploadEnrollmentImagesRequest{
			Content: &tetherpb.UploadEnrollmentImagesRequest_Image{Image: img}}); err != nil {
			return nil, err
		}
	}
	op, err := stream.CloseAndRecv()
	if err != nil {
		return nil, wrap(method, err)
	}
	return op, nil
}

// EnrollOperator runs a live enrollment in front of the robot's camera and
// calls progress (when non-nil) with every update; it returns the enrolled
// operator once the server reports STAGE_DONE. timeout is the server-side
// limit (0 = the server's default, 60 s). ctx gets no default deadline here:
// cancel it to abandon the enrollment (ErrCanceled; nothing is stored).
func (c *Client) EnrollOperator(ctx context.Context, name string, timeout time.Duration,
	progress func(*tetherpb.EnrollmentProgress)) (*tetherpb.Operator, error) {
	const method = "EnrollOperator"
	ctx, cancel := context.WithCancel(ctx)
	defer cancel()
	stream, err := c.rpc.EnrollOperator(ctx, &tetherpb.EnrollOperatorRequest{Name: name, TimeoutS: timeout.Seconds()})
	if err != nil {
		return nil, wrap(method, err)
	}
	for {
		p, err := stream.Recv()
		if errors.Is(err, io.EOF) {
			return nil, &Error{Code: codes.Unknown, Message: "stream ended before STAGE_DONE", Method: method}
		}
		if err != nil {
			return nil, wrap(method, err)
		}
		if progress != nil {
			progress(p)
		}
		if p.Stage == tetherpb.EnrollmentProgress_STAGE_DONE {
			return p.Operator, nil
		}
	}
}

// IdentifyImage finds the faces and people in a photo (JPEG or PNG) and the
// best operator of each ("" = unknown).
func (c *Client) IdentifyImage(ctx context.Context, image []byte) (*tetherpb.IdentifyImageResponse, error) {
	return unary(c, ctx, "IdentifyImage", c.rpc.IdentifyImage, &tetherpb.IdentifyImageRequest{Image: image})
}

// ---------------------------------------------------------------- Target

// SetTarget makes the robot follow the operator with this resource name
// (ErrNotFound when unknown).
func (c *Client) SetTarget(ctx context.Context, operator string) (*tetherpb.Target, error) {
	return unary(c, ctx, "SetTarget", c.rpc.SetTarget, &tetherpb.SetTargetRequest{Operator: operator})
}

// GetTarget returns who is followed and the tracking state.
func (c *Client) GetTarget(ctx context.Context) (*tetherpb.Target, error) {
	return unary(c, ctx, "GetTarget", c.rpc.GetTarget, &tetherpb.GetTargetRequest{})
}

// ClearTarget stops following anyone (the pose stream goes on with
// TARGET_STATE_NO_TARGET).
func (c *Client) ClearTarget(ctx context.Context) (*tetherpb.Target, error) {
	return unary(c, ctx, "ClearTarget", c.rpc.ClearTarget, &tetherpb.ClearTargetRequest{})
}

// ---------------------------------------------------------------- Tracks and status

// ListTracks returns every live track around the robot.
func (c *Client) ListTracks(ctx context.Context) (*tetherpb.ListTracksResponse, error) {
	return unary(c, ctx, "ListTracks", c.rpc.ListTracks, &tetherpb.ListTracksRequest{})
}

// SystemStatus returns the sensors' and the service's state and counters.
func (c *Client) SystemStatus(ctx context.Context) (*tetherpb.SystemStatus, error) {
	return unary(c, ctx, "GetSystemStatus", c.rpc.GetSystemStatus, &tetherpb.GetSystemStatusRequest{})
}

// ---------------------------------------------------------------- Odometry

// OdometryPublisher streams the robot's motion (PublishOdometry). Send
// samples, then Close for the number the server accepted.
type OdometryPublisher struct {
	stream tetherpb.Tracker_PublishOdometryClient
	cancel context.CancelFunc
}

// PublishOdometry opens the odometry stream; it lives until Close or until
// ctx ends (no default deadline).
func (c *Client) PublishOdometry(ctx context.Context) (*OdometryPublisher, error) {
	ctx, cancel := context.WithCancel(ctx)
	stream, err := c.rpc.PublishOdometry(ctx)
	if err != nil {
		cancel()
		return nil, wrap("PublishOdometry", err)
	}
	return &OdometryPublisher{stream: stream, cancel: cancel}, nil
}

// Send sends one sample (it needs Time and finite numbers). When the server
// has ended the stream (a bad sample), Send returns its error.
func (p *OdometryPublisher) Send(s *tetherpb.OdometrySample) error {
	if err := p.stream.Send(s); err != nil {
		if errors.Is(err, io.EOF) {
			_, err = p.stream.CloseAndRecv()
		}
		return wrap("PublishOdometry", err)
	}
	return nil
}

// Close ends the stream and returns how many samples the server accepted.
func (p *OdometryPublisher) Close() (uint64, error) {
	defer p.cancel()
	resp, err := p.stream.CloseAndRecv()
	if err != nil {
		return 0, wrap("PublishOdometry", err)
	}
	return resp.Accepted, nil
}
