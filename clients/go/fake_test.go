package tether_test

// Tests against an in-test grpc-go Tracker server: TLS (a CA, server and
// client certificates made here with crypto/x509), mutual TLS, the bearer
// token, deadlines and the stream's resubscribe logic.

import (
	"context"
	"crypto/ecdsa"
	"crypto/elliptic"
	"crypto/rand"
	"crypto/tls"
	"crypto/x509"
	"crypto/x509/pkix"
	"encoding/pem"
	"errors"
	"math/big"
	"net"
	"os"
	"path/filepath"
	"sync"
	"sync/atomic"
	"testing"
	"time"

	"google.golang.org/grpc"
	"google.golang.org/grpc/codes"
	"google.golang.org/grpc/credentials"
	"google.golang.org/grpc/metadata"
	"google.golang.org/grpc/peer"
	"google.golang.org/grpc/status"

	tether "tether.dev/tether/clients/go"
	"tether.dev/tether/clients/go/tetherpb"
)

// fakeTracker answers GetSystemStatus and StreamTargetPose through funcs.
type fakeTracker struct {
	tetherpb.UnimplementedTrackerServer
	status func(ctx context.Context) (*tetherpb.SystemStatus, error)
	poses  func(req *tetherpb.StreamTargetPoseRequest, s tetherpb.Tracker_StreamTargetPoseServer) error
}

func (f *fakeTracker) GetSystemStatus(ctx context.Context, _ *tetherpb.GetSystemStatusRequest) (*tetherpb.SystemStatus, error) {
	return f.status(ctx)
}

func (f *fakeTracker) StreamTargetPose(req *tetherpb.StreamTargetPoseRequest, s tetherpb.Tracker_StreamTargetPoseServer) error {
	return f.poses(req, s)
}

// serve runs a fake on a loopback port until the test ends.
func serve(t *testing.T, f *fakeTracker, opts ...grpc.ServerOption) string {
	t.Helper()
	l, err := net.Listen("tcp", "127.0.0.1:0")
	if err != nil {
		t.Fatal(err)
	}
	s := grpc.NewServer(opts...)
	tetherpb.RegisterTrackerServer(s, f)
	go s.Serve(l)
	t.Cleanup(s.Stop)
	return l.Addr().String()
}

func newClient(t *testing.T, addr string, opts ...tether.Option) *tether.Client {
	t.Helper()
	c, err := tether.New(addr, opts...)
	if err != nil {
		t.Fatal(err)
	}
	t.Cleanup(func() { c.Close() })
	return c
}

// ---------------------------------------------------------------- certificates

type pki struct {
	dir                  string
	caFile               string
	serverCert           tls.Certificate
	clientCert, clientKe string
	pool                 *x509.CertPool
}

func writePEM(t *testing.T, path, kind string, der []byte) {
	t.Helper()
	if err := os.WriteFile(path, pem.EncodeToMemory(&pem.Block{Type: kind, Bytes: der}), 0o600); err != nil {
		t.Fatal(err)
	}
}

// newPKI makes a self-signed CA, a server certificate for 127.0.0.1 and
// localhost, and a client certificate "agv-1", all signed by the CA.
func newPKI(t *testing.T) *pki {
	t.Helper()
	dir := t.TempDir()
	key := func() *ecdsa.PrivateKey {
		k, err := ecdsa.GenerateKey(elliptic.P256(), rand.Reader)
		if err != nil {
			t.Fatal(err)
		}
		return k
	}
	serial := int64(1)
	template := func(cn string) *x509.Certificate {
		serial++
		return &x509.Certificate{
			SerialNumber: big.NewInt(serial), Subject: pkix.Name{CommonName: cn},
			NotBefore: time.Now().Add(-time.Hour), NotAfter: time.Now().Add(time.Hour),
		}
	}
	caKey := key()
	caT := template("tether test CA")
	caT.IsCA, caT.BasicConstraintsValid = true, true
	caT.KeyUsage = x509.KeyUsageCertSign | x509.KeyUsageDigitalSignature
	caDER, err := x509.CreateCertificate(rand.Reader, caT, caT, &caKey.PublicKey, caKey)
	if err != nil {
		t.Fatal(err)
	}
	ca, _ := x509.ParseCertificate(caDER)
	p := &pki{dir: dir, caFile: filepath.Join(dir, "ca.pem"), pool: x509.NewCertPool()}
	p.pool.AddCert(ca)
	writePEM(t, p.caFile, "CERTIFICATE", caDER)

	leaf := func(cn string, usage x509.ExtKeyUsage, certFile, keyFile string) {
		k := key()
		tpl := template(cn)
		tpl.KeyUsage = x509.KeyUsageDigitalSignature
		tpl.ExtKeyUsage = []x509.ExtKeyUsage{usage}
		if usage == x509.ExtKeyUsageServerAuth {
			tpl.IPAddresses = []net.IP{net.ParseIP("127.0.0.1")}
			tpl.DNSNames = []string{"localhost"}
		}
		der, err := x509.CreateCertificate(rand.Reader, tpl, ca, &k.PublicKey, caKey)
		if err != nil {
			t.Fatal(err)
		}
		kder, err := x509.MarshalECPrivateKey(k)
		if err != nil {
			t.Fatal(err)
		}
		writePEM(t, certFile, "CERTIFICATE", der)
		writePEM(t, keyFile, "EC PRIVATE KEY", kder)
	}
	leaf("127.0.0.1", x509.ExtKeyUsageServerAuth, filepath.Join(dir, "server.pem"), filepath.Join(dir, "server.key"))
	p.serverCert, err = tls.LoadX509KeyPair(filepath.Join(dir, "server.pem"), filepath.Join(dir, "server.key"))
	if err != nil {
		t.Fatal(err)
	}
	p.clientCert, p.clientKe = filepath.Join(dir, "client.pem"), filepath.Join(dir, "client.key")
	leaf("agv-1", x509.ExtKeyUsageClientAuth, p.clientCert, p.clientKe)
	return p
}

// authCheck is what the fake's handlers check on every call: the bearer
// token and (with mutual TLS) the client certificate.
func authCheck(ctx context.Context, token string, needClientCert bool) error {
	md, _ := metadata.FromIncomingContext(ctx)
	if got := md.Get("authorization"); len(got) != 1 || got[0] != "Bearer "+token {
		return status.Errorf(codes.Unauthenticated, "authorization: want the bearer token, got %q", got)
	}
	if needClientCert {
		p, ok := peer.FromContext(ctx)
		info, _ := p.AuthInfo.(credentials.TLSInfo)
		if !ok || len(info.State.VerifiedChains) == 0 || info.State.PeerCertificates[0].Subject.CommonName != "agv-1" {
			return status.Error(codes.PermissionDenied, "no verified client certificate agv-1")
		}
	}
	return nil
}

func TestTLSAndBearerToken(t *testing.T) {
	p := newPKI(t)
	const token = "s3cret-token"
	var calls atomic.Int32
	f := &fakeTracker{
		status: func(ctx context.Context) (*tetherpb.SystemStatus, error) {
			calls.Add(1)
			if err := authCheck(ctx, token, true); err != nil {
				return nil, err
			}
			return &tetherpb.SystemStatus{Version: "fake", Source: "tls-test"}, nil
		},
		poses: func(_ *tetherpb.StreamTargetPoseRequest, s tetherpb.Tracker_StreamTargetPoseServer) error {
			if err := authCheck(s.Context(), token, true); err != nil {
				return err
			}
			for i := uint64(1); i <= 3; i++ {
				if err := s.Send(&tetherpb.TargetPose{Sequence: i, Frame: "robot"}); err != nil {
					return err
				}
			}
			<-s.Context().Done()
			return nil
		},
	}
	addr := serve(t, f, grpc.Creds(credentials.NewTLS(&tls.Config{
		Certificates: []tls.Certificate{p.serverCert}, ClientCAs: p.pool,
		ClientAuth: tls.RequireAndVerifyClientCert, MinVersion: tls.VersionTLS12,
	})))
	ctx, cancel := context.WithTimeout(context.Background(), 10*time.Second)
	defer cancel()

	// Mutual TLS and the right token: unary and streaming calls both carry it.
	good := newClient(t, addr, tether.WithTLSFiles(p.caFile, p.clientCert, p.clientKe), tether.WithBearerToken(token))
	st, err := good.SystemStatus(ctx)
	if err != nil || st.Source != "tls-test" {
		t.Fatalf("SystemStatus over mutual TLS: %v, %v", st, err)
	}
	var seqs []uint64
	err = good.WatchTargetPose(ctx, tether.StreamOptions{}, func(pose *tetherpb.TargetPose) error {
		seqs = append(seqs, pose.Sequence)
		if len(seqs) == 3 {
			return tether.Stop
		}
		return nil
	})
	if err != nil || len(seqs) != 3 {
		t.Fatalf("stream over mutual TLS: %v, %v", seqs, err)
	}

	// A token source is asked on every call.
	var asked atomic.Int32
	src := newClient(t, addr, tether.WithTLSFiles(p.caFile, p.clientCert, p.clientKe),
		tether.WithTokenSource(func(context.Context) (string, error) { asked.Add(1); return token, nil }))
	for i := 0; i < 2; i++ {
		if _, err := src.SystemStatus(ctx); err != nil {
			t.Fatal(err)
		}
	}
	if asked.Load() != 2 {
		t.Errorf("token source asked %d times, want 2", asked.Load())
	}

	// The wrong token: the server's UNAUTHENTICATED as a typed error.
	bad := newClient(t, addr, tether.WithTLSFiles(p.caFile, p.clientCert, p.clientKe), tether.WithBearerToken("wrong"))
	_, err = bad.SystemStatus(ctx)
	if !errors.Is(err, tether.ErrUnauthenticated) {
		t.Errorf("wrong token: %v, want ErrUnauthenticated", err)
	}
	// The same on the stream: not retried.
	err = bad.WatchTargetPose(ctx, tether.StreamOptions{}, func(*tetherpb.TargetPose) error { return nil })
	if !errors.Is(err, tether.ErrUnauthenticated) {
		t.Errorf("wrong token on the stream: %v, want ErrUnauthenticated", err)
	}

	// No client certificate: the server refuses the handshake.
	before := calls.Load()
	noCert := newClient(t, addr, tether.WithTLSFiles(p.caFile, "", ""), tether.WithBearerToken(token))
	if _, err := noCert.SystemStatus(ctx); !errors.Is(err, tether.ErrUnavailable) {
		t.Errorf("no client certificate: %v, want ErrUnavailable", err)
	}
	// A client that does not trust the CA (system roots only) refuses the server.
	untrusted := newClient(t, addr, tether.WithTLSFiles("", p.clientCert, p.clientKe), tether.WithBearerToken(token))
	if _, err := untrusted.SystemStatus(ctx); !errors.Is(err, tether.ErrUnavailable) {
		t.Errorf("untrusted server: %v, want ErrUnavailable", err)
	}
	if calls.Load() != before {
		t.Error("a call without a valid TLS handshake reached the handler")
	}
}

func TestTokenNeedsTLS(t *testing.T) {
	if _, err := tether.New("127.0.0.1:1", tether.WithBearerToken("x")); err == nil {
		t.Error("a bearer token over plaintext should be refused")
	}
	const token = "local"
	addr := serve(t, &fakeTracker{status: func(ctx context.Context) (*tetherpb.SystemStatus, error) {
		if err := authCheck(ctx, token, false); err != nil {
			return nil, err
		}
		return &tetherpb.SystemStatus{}, nil
	}})
	c := newClient(t, addr, tether.WithBearerToken(token), tether.WithTokenOverPlaintext())
	if _, err := c.SystemStatus(context.Background()); err != nil {
		t.Errorf("token over plaintext when allowed: %v", err)
	}
	if _, err := tether.New("x:1", tether.WithTLSFiles("/nonexistent/ca.pem", "", "")); err == nil {
		t.Error("a missing CA file should fail New")
	}
	if _, err := tether.New("x:1", tether.WithTLSFiles("", "/tmp/only-cert.pem", "")); err == nil {
		t.Error("a certificate without a key should fail New")
	}
}

func TestDeadlines(t *testing.T) {
	var sawDeadline atomic.Bool
	addr := serve(t, &fakeTracker{status: func(ctx context.Context) (*tetherpb.SystemStatus, error) {
		_, ok := ctx.Deadline()
		sawDeadline.Store(ok)
		select {
		case <-time.After(400 * time.Millisecond):
			return &tetherpb.SystemStatus{Version: "slow"}, nil
		case <-ctx.Done():
			// Answer late: the client's own deadline must be what it reports.
			time.Sleep(300 * time.Millisecond)
			return nil, status.Error(codes.Internal, "the server-side deadline")
		}
	}})
	c := newClient(t, addr, tether.WithTimeout(150*time.Millisecond))
	start := time.Now()
	_, err := c.SystemStatus(context.Background())
	if !errors.Is(err, tether.ErrDeadlineExceeded) || !errors.Is(err, context.DeadlineExceeded) {
		t.Fatalf("default deadline: %v, want ErrDeadlineExceeded", err)
	}
	if el := time.Since(start); el > 350*time.Millisecond {
		t.Errorf("the default 150 ms deadline took %v", el)
	}
	if !sawDeadline.Load() {
		t.Error("the server saw no deadline")
	}
	// The context's own deadline wins over the default (longer here).
	ctx, cancel := context.WithTimeout(context.Background(), 3*time.Second)
	defer cancel()
	if st, err := c.SystemStatus(ctx); err != nil || st.Version != "slow" {
		t.Errorf("with a 3 s context deadline: %v, %v", st, err)
	}
	// And without any default, the call has no deadline at all.
	none := newClient(t, addr, tether.WithTimeout(0))
	if _, err := none.SystemStatus(context.Background()); err != nil || sawDeadline.Load() {
		t.Errorf("WithTimeout(0): %v, deadline seen %v", err, sawDeadline.Load())
	}
}

func TestStreamResubscribes(t *testing.T) {
	// Each subscription sends 3 poses, then fails: UNAVAILABLE for the first
	// two, then it stays open.
	var subs atomic.Int32
	addr := serve(t, &fakeTracker{poses: func(req *tetherpb.StreamTargetPoseRequest, s tetherpb.Tracker_StreamTargetPoseServer) error {
		n := subs.Add(1)
		if req.MaxRateHz != 7 || !req.IncludeSources {
			return status.Error(codes.InvalidArgument, "request not passed on")
		}
		for i := 1; i <= 3; i++ {
			if err := s.Send(&tetherpb.TargetPose{Sequence: uint64(100*n) + uint64(i)}); err != nil {
				return err
			}
		}
		if n <= 2 {
			return status.Error(codes.Unavailable, "server is shutting down")
		}
		<-s.Context().Done()
		return nil
	}})
	c := newClient(t, addr)
	fast := tether.Backoff{Initial: 10 * time.Millisecond, Max: 50 * time.Millisecond, Multiplier: 2}
	var mu sync.Mutex
	var events []tether.ReconnectEvent
	var seqs []uint64
	ctx, cancel := context.WithTimeout(context.Background(), 10*time.Second)
	defer cancel()
	err := c.WatchTargetPose(ctx, tether.StreamOptions{MaxRateHz: 7, IncludeSources: true, Backoff: &fast,
		OnReconnect: func(e tether.ReconnectEvent) { mu.Lock(); events = append(events, e); mu.Unlock() }},
		func(p *tetherpb.TargetPose) error {
			seqs = append(seqs, p.Sequence)
			if len(seqs) == 9 {
				return tether.Stop
			}
			return nil
		})
	if err != nil {
		t.Fatal(err)
	}
	want := []uint64{101, 102, 103, 201, 202, 203, 301, 302, 303}
	for i := range want {
		if seqs[i] != want[i] {
			t.Fatalf("sequences %v, want %v", seqs, want)
		}
	}
	if len(events) != 2 {
		t.Fatalf("%d reconnect events, want 2: %+v", len(events), events)
	}
	for _, e := range events {
		// Each stream delivered messages, so each retry is attempt 1 again.
		if e.Attempt != 1 || !errors.Is(e.Err, tether.ErrUnavailable) || e.Delay <= 0 {
			t.Errorf("event %+v", e)
		}
	}
}

func TestStreamBackoffGrowsAndStops(t *testing.T) {
	// Always UNAVAILABLE before any message: the attempts count up.
	var subs atomic.Int32
	addr := serve(t, &fakeTracker{poses: func(*tetherpb.StreamTargetPoseRequest, tetherpb.Tracker_StreamTargetPoseServer) error {
		if subs.Add(1) == 5 {
			return status.Error(codes.InvalidArgument, "max_rate_hz: must be a finite number >= 0")
		}
		return status.Error(codes.Unavailable, "down")
	}})
	c := newClient(t, addr)
	fast := tether.Backoff{Initial: 5 * time.Millisecond, Max: 40 * time.Millisecond, Multiplier: 2}
	var attempts []int
	err := c.WatchTargetPose(context.Background(), tether.StreamOptions{Backoff: &fast,
		OnReconnect: func(e tether.ReconnectEvent) { attempts = append(attempts, e.Attempt) }},
		func(*tetherpb.TargetPose) error { return nil })
	if !errors.Is(err, tether.ErrInvalidArgument) {
		t.Fatalf("err = %v, want the non-retryable ErrInvalidArgument", err)
	}
	if len(attempts) != 4 || attempts[0] != 1 || attempts[3] != 4 {
		t.Errorf("attempts %v, want [1 2 3 4]", attempts)
	}

	// MaxAttempts: gives up after that many failures in a row.
	subs.Store(10)
	attempts = nil
	err = c.WatchTargetPose(context.Background(), tether.StreamOptions{Backoff: &fast, MaxAttempts: 3,
		OnReconnect: func(e tether.ReconnectEvent) { attempts = append(attempts, e.Attempt) }},
		func(*tetherpb.TargetPose) error { return nil })
	if !errors.Is(err, tether.ErrUnavailable) || len(attempts) != 3 || subs.Load() != 14 {
		t.Errorf("MaxAttempts 3: %v after %d subscriptions, retries %v", err, subs.Load()-10, attempts)
	}

	// NoReconnect: the first error ends it.
	subs.Store(0)
	err = c.WatchTargetPose(context.Background(), tether.StreamOptions{NoReconnect: true},
		func(*tetherpb.TargetPose) error { return nil })
	if !errors.Is(err, tether.ErrUnavailable) || subs.Load() != 1 {
		t.Errorf("NoReconnect: %v after %d subscriptions", err, subs.Load())
	}
}

func TestStreamStallAndChannel(t *testing.T) {
	// One pose, then silence: the stall timeout resubscribes.
	var subs atomic.Int32
	addr := serve(t, &fakeTracker{poses: func(_ *tetherpb.StreamTargetPoseRequest, s tetherpb.Tracker_StreamTargetPoseServer) error {
		n := subs.Add(1)
		if err := s.Send(&tetherpb.TargetPose{Sequence: uint64(n)}); err != nil {
			return err
		}
		<-s.Context().Done()
		return nil
	}})
	c := newClient(t, addr)
	fast := tether.Backoff{Initial: 5 * time.Millisecond, Max: 20 * time.Millisecond, Multiplier: 2}
	var stalls atomic.Int32
	sub := c.TargetPoses(context.Background(), tether.StreamOptions{StallTimeout: 100 * time.Millisecond, Backoff: &fast,
		OnReconnect: func(e tether.ReconnectEvent) {
			if errors.Is(e.Err, tether.ErrUnavailable) {
				stalls.Add(1)
			}
		}})
	var got []uint64
	for p := range sub.C {
		got = append(got, p.Sequence)
		if len(got) == 3 {
			sub.Cancel()
		}
	}
	if err := sub.Err(); err != nil {
		t.Errorf("Err after Cancel = %v, want nil", err)
	}
	if len(got) < 3 || got[0] != 1 || got[1] != 2 || got[2] != 3 || stalls.Load() < 2 {
		t.Errorf("poses %v, %d stalls", got, stalls.Load())
	}

	// A context that ends: the channel closes and Err says why.
	ctx, cancel := context.WithTimeout(context.Background(), 50*time.Millisecond)
	defer cancel()
	sub = c.TargetPoses(ctx, tether.StreamOptions{})
	for range sub.C {
	}
	if err := sub.Err(); !errors.Is(err, tether.ErrDeadlineExceeded) {
		t.Errorf("Err after the deadline = %v, want ErrDeadlineExceeded", err)
	}
}
