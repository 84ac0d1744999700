// Package tether is a Go client of tetherd's tether.v1 API: operators,
// enrollment, identity queries, target selection, tracks, odometry, status,
// and the followed operator's pose as a stream that reconnects by itself.
//
//	c, err := tether.New("127.0.0.1:50051")                      // plaintext
//	c, err := tether.New("robot:50051",
//		tether.WithTLSFiles("ca.pem", "client.pem", "client.key"),  // TLS, mutual TLS
//		tether.WithBearerToken(os.Getenv("TETHER_TOKEN")))          // authorization: Bearer ...
//	defer c.Close()
//
//	st, err := c.SystemStatus(ctx)                                 // deadline: WithTimeout, or ctx's own
//	err = c.WatchTargetPose(ctx, tether.StreamOptions{MaxRateHz: 20},
//		func(p *tetherpb.TargetPose) error { ...; return nil })      // until ctx ends or fn returns tether.Stop
//
// Every failure is an *Error carrying the gRPC code; test it with errors.Is
// and the sentinels (ErrNotFound, ErrInvalidArgument, ...). The messages and
// the stubs are in package tetherpb, generated from proto/tether/v1.
package tether

import (
	"context"
	"crypto/tls"
	"crypto/x509"
	"errors"
	"fmt"
	"os"
	"time"

	"google.golang.org/grpc"
	"google.golang.org/grpc/backoff"
	"google.golang.org/grpc/credentials"

	"tether.dev/tether/clients/go/tetherpb"
)

// DefaultTimeout is the deadline of a unary call whose context has none.
const DefaultTimeout = 10 * time.Second

// Client talks to one tetherd. It is safe for concurrent use; Close it when
// done.
type Client struct {
	conn    *grpc.ClientConn
	rpc     tetherpb.TrackerClient
	timeout time.Duration
	backoff Backoff
	owned   bool
}

type config struct {
	timeout        time.Duration
	backoff        Backoff
	tls            *tls.Config
	tlsErr         error
	token          TokenSource
	tokenPlaintext bool
	dialOpts       []grpc.DialOption
	conn           *grpc.ClientConn
}

// Option configures New.
type Option func(*config)

// WithTimeout sets the deadline of unary calls whose context has none
// (default DefaultTimeout; 0 or less: no deadline). A context with a
// deadline of its own always wins: context.WithTimeout(ctx, time.Minute).
// Streams get no default deadline.
func WithTimeout(d time.Duration) Option { return func(c *config) { c.timeout = d } }

// WithBackoff sets how long streams wait before resubscribing (default
// DefaultBackoff); StreamOptions.Backoff overrides it per stream.
func WithBackoff(b Backoff) Option { return func(c *config) { c.backoff = b } }

// WithTLS connects over TLS with this configuration (set RootCAs for a
// private CA, Certificates for mutual TLS, ServerName to override the name
// checked against the server's certificate).
func WithTLS(cfg *tls.Config) Option {
	return func(c *config) { c.tls = cfg.Clone() }
}

// WithTLSFiles connects over TLS trusting the CA certificates in caFile (PEM;
// "" = the system's roots) and, when certFile and keyFile are given,
// presenting that client certificate (mutual TLS).
func WithTLSFiles(caFile, certFile, keyFile string) Option {
	return func(c *config) {
		cfg, err := TLSConfigFromFiles(caFile, certFile, keyFile)
		if err != nil {
			c.tlsErr = err
			return
		}
		c.tls = cfg
	}
}

// TLSConfigFromFiles builds the client TLS configuration WithTLSFiles uses.
func TLSConfigFromFiles(caFile, certFile, keyFile string) (*tls.Config, error) {
	cfg := &tls.Config{MinVersion: tls.VersionTLS12}
	if caFile != "" {
		pem, err := os.ReadFile(caFile)
		if err != nil {
			return nil, fmt.Errorf("tether: CA file: %w", err)
		}
		pool := x509.NewCertPool()
		if !pool.AppendCertsFromPEM(pem) {
			return nil, fmt.Errorf("tether: CA file %s: no PEM certificate in it", caFile)
		}
		cfg.RootCAs = pool
	}
	if (certFile == "") != (keyFile == "") {
		return nil, errors.New("tether: a client certificate needs both the certificate and the key file")
	}
	if certFile != "" {
		cert, err := tls.LoadX509KeyPair(certFile, keyFile)
		if err != nil {
			return nil, fmt.Errorf("tether: client certificate: %w", err)
		}
		cfg.Certificates = []tls.Certificate{cert}
	}
	return cfg, nil
}

// TokenSource returns the bearer token to send with a call (called once per
// call, so it may refresh the token).
type TokenSource func(ctx context.Context) (string, error)

// WithBearerToken sends "authorization: Bearer <token>" with every call. It
// needs TLS (WithTLS or WithTLSFiles) unless WithTokenOverPlaintext is given.
// An empty token sends nothing.
func WithBearerToken(token string) Option {
	return func(c *config) {
		if token == "" {
			c.token = nil
			return
		}
		c.token = func(context.Context) (string, error) { return token, nil }
	}
}

// WithTokenSource is WithBearerToken with a token fetched for every call.
func WithTokenSource(src TokenSource) Option { return func(c *config) { c.token = src } }

// WithTokenOverPlaintext allows a bearer token on a plaintext connection
// (a loopback link or a trusted tunnel only: the token travels in clear).
func WithTokenOverPlaintext() Option { return func(c *config) { c.tokenPlaintext = true } }

// WithDialOptions adds gRPC dial options (keepalive, interceptors, ...).
func WithDialOptions(opts ...grpc.DialOption) Option {
	return func(c *config) { c.dialOpts = append(c.dialOpts, opts...) }
}

// WithConn uses an existing connection instead of dialing; the target passed
// to New is ignored and Close leaves the connection open. The transport and
// token options do not apply to it.
func WithConn(conn *grpc.ClientConn) Option { return func(c *config) { c.conn = conn } }

// bearer is the per-RPC credential behind WithBearerToken.
type bearer struct {
	src    TokenSource
	secure bool
}

func (b bearer) GetRequestMetadata(ctx context.Context, _ ...string) (map[string]string, error) {
	token, err := b.src(ctx)
	if err != nil {
		return nil, fmt.Errorf("tether: bearer token: %w", err)
	}
	if token == "" {
		return nil, nil
	}
	return map[string]string{"authorization": "Bearer " + token}, nil
}

func (b bearer) RequireTransportSecurity() bool { return b.secure }

// New connects to tetherd at target ("host:port", or any gRPC target). It
// does not wait for the server: calls fail with ErrUnavailable while it is
// unreachable, and WaitReady waits for it.
func New(target string, opts ...Option) (*Client, error) {
	cfg := config{timeout: DefaultTimeout, backoff: DefaultBackoff}
	for _, o := range opts {
		o(&cfg)
	}
	if cfg.tlsErr != nil {
		return nil, cfg.tlsErr
	}
	c := &Client{timeout: cfg.timeout, backoff: cfg.backoff}
	if cfg.conn != nil {
		c.conn = cfg.conn
	} else {
		var dial []grpc.DialOption
		if cfg.tls != nil {
			dial = append(dial, grpc.WithTransportCredentials(credentials.NewTLS(cfg.tls)))
		} else {
			if cfg.token != nil && !cfg.tokenPlaintext {
				return nil, errors.New("tether: a bearer token needs TLS (WithTLS, WithTLSFiles) or WithTokenOverPlaintext")
			}
			dial = append(dial, grpc.WithInsecure())
		}
		if cfg.token != nil {
			dial = append(dial, grpc.WithPerRPCCredentials(bearer{src: cfg.token, secure: cfg.tls != nil}))
		}
		// gRPC's own reconnect backoff follows ours, so a restarted server
		// is found as soon as a stream resubscribes.
		b := cfg.backoff.normalized()
		dial = append(dial, grpc.WithConnectParams(grpc.ConnectParams{
			Backoff: backoff.Config{BaseDelay: b.Initial, Multiplier: b.Multiplier,
				Jitter: b.Jitter, MaxDelay: b.Max},
			MinConnectTimeout: 5 * time.Second,
		}))
		dial = append(dial, cfg.dialOpts...)
		conn, err := grpc.Dial(target, dial...)
		if err != nil {
			return nil, fmt.Errorf("tether: dial %s: %w", target, err)
		}
		c.conn, c.owned = conn, true
	}
	c.rpc = tetherpb.NewTrackerClient(c.conn)
	return c, nil
}

// Close closes the connection (unless it came from WithConn).
func (c *Client) Close() error {
	if !c.owned {
		return nil
	}
	return c.conn.Close()
}

// Conn is the underlying gRPC connection.
func (c *Client) Conn() *grpc.ClientConn { return c.conn }

// Raw is the generated Tracker stub, for what this package does not wrap.
func (c *Client) Raw() tetherpb.TrackerClient { return c.rpc }

// WaitReady blocks until the server answers (a GetSystemStatus that waits for
// the connection) or ctx ends; without a deadline in ctx it waits up to the
// client's timeout.
func (c *Client) WaitReady(ctx context.Context) error {
	ctx, cancel := c.unaryContext(ctx)
	defer cancel()
	_, err := c.rpc.GetSystemStatus(ctx, &tetherpb.GetSystemStatusRequest{}, grpc.WaitForReady(true))
	return wrap("GetSystemStatus", err)
}

// unaryContext gives ctx the default deadline when it has none.
func (c *Client) unaryContext(ctx context.Context) (context.Context, context.CancelFunc) {
	if ctx == nil {
		ctx = context.Background()
	}
	if _, ok := ctx.Deadline(); ok || c.timeout <= 0 {
		return ctx, func() {}
	}
	return context.WithTimeout(ctx, c.timeout)
}

// unary runs one unary RPC with the default deadline and a typed error.
func unary[Req, Resp any](c *Client, ctx context.Context, method string,
	call func(context.Context, *Req, ...grpc.CallOption) (*Resp, error), req *Req) (*Resp, error) {
	ctx, cancel := c.unaryContext(ctx)
	defer cancel()
	resp, err := call(ctx, req)
	if err != nil {
		return nil, wrap(method, err)
	}
	return resp, nil
}
