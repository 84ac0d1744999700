package tether_test

// Integration tests against the real tetherd ($TETHERD; skipped when unset),
// started by each test on a free port with the built-in simulator.

import (
	"context"
	"errors"
	"os"
	"path/filepath"
	"strings"
	"sync"
	"testing"
	"time"

	"google.golang.org/protobuf/types/known/timestamppb"

	tether "tether.dev/tether/clients/go"
	"tether.dev/tether/clients/go/internal/tetherdtest"
	"tether.dev/tether/clients/go/tetherpb"
)

const simOperator = "operators/sim-operator"

func startTetherd(t *testing.T) (*tetherdtest.Server, *tether.Client) {
	t.Helper()
	srv := tetherdtest.Start(t)
	c := newClient(t, srv.Addr, tether.WithTimeout(5*time.Second))
	ctx, cancel := context.WithTimeout(context.Background(), 10*time.Second)
	defer cancel()
	if err := c.WaitReady(ctx); err != nil {
		t.Fatalf("tetherd at %s: %v", srv.Addr, err)
	}
	return srv, c
}

func wantCode(t *testing.T, what string, err error, sentinel error, prefix string) {
	t.Helper()
	var e *tether.Error
	if !errors.Is(err, sentinel) || !errors.As(err, &e) {
		t.Errorf("%s: %v, want %v", what, err, sentinel)
		return
	}
	if !strings.HasPrefix(e.Message, prefix) {
		t.Errorf("%s: message %q, want it to start with %q", what, e.Message, prefix)
	}
}

func TestTetherdUnaryCalls(t *testing.T) {
	_, c := startTetherd(t)
	ctx := context.Background()

	st, err := c.SystemStatus(ctx)
	if err != nil || st.Source != "simulator" || st.Version == "" {
		t.Fatalf("SystemStatus: %v, %v", st, err)
	}

	// Operators: create, get, list (paged), delete.
	run := strings.ToLower(strings.ReplaceAll(t.Name(), "Test", "")) // "tetherdunarycalls"
	ids := []string{"go-a-" + run, "go-b-" + run, "go-c-" + run}
	for _, id := range ids {
		op, err := c.CreateOperator(ctx, id, "Go "+id)
		if err != nil || op.Name != tether.OperatorName(id) || op.DisplayName != "Go "+id || op.CreateTime == nil {
			t.Fatalf("CreateOperator(%s): %v, %v", id, op, err)
		}
	}
	op, err := c.GetOperator(ctx, tether.OperatorName(ids[0]))
	if err != nil || op.DisplayName != "Go "+ids[0] || op.FaceTemplates != 0 {
		t.Errorf("GetOperator: %v, %v", op, err)
	}
	page, err := c.ListOperators(ctx, 2, "")
	if err != nil || len(page.Operators) != 2 || page.NextPageToken == "" {
		t.Errorf("ListOperators(2): %v, %v", page, err)
	}
	all, err := c.AllOperators(ctx, 1)
	if err != nil {
		t.Fatal(err)
	}
	names := map[string]bool{}
	for _, o := range all {
		names[o.Name] = true
	}
	for _, want := range []string{simOperator, tether.OperatorName(ids[0]), tether.OperatorName(ids[1]), tether.OperatorName(ids[2])} {
		if !names[want] {
			t.Errorf("AllOperators(1) lacks %s: %v", want, names)
		}
	}

	// Typed errors.
	_, err = c.CreateOperator(ctx, ids[0], "Again")
	wantCode(t, "duplicate id", err, tether.ErrAlreadyExists, `operator "`+ids[0]+`" already exists`)
	_, err = c.CreateOperator(ctx, "1bad", "X")
	wantCode(t, "bad id", err, tether.ErrInvalidArgument, "operator_id: ")
	_, err = c.CreateOperator(ctx, "good-id", "")
	wantCode(t, "empty display name", err, tether.ErrInvalidArgument, "operator.display_name: ")
	_, err = c.GetOperator(ctx, "alice")
	wantCode(t, "bare id", err, tether.ErrInvalidArgument, "name: ")
	_, err = c.ListOperators(ctx, -1, "")
	wantCode(t, "page size", err, tether.ErrInvalidArgument, "page_size: ")
	_, err = c.ListOperators(ctx, 0, "not-a-token-!")
	wantCode(t, "page token", err, tether.ErrInvalidArgument, "page_token: ")
	for _, id := range ids {
		if err := c.DeleteOperator(ctx, tether.OperatorName(id)); err != nil {
			t.Errorf("DeleteOperator(%s): %v", id, err)
		}
	}
	_, err = c.GetOperator(ctx, tether.OperatorName(ids[0]))
	wantCode(t, "deleted", err, tether.ErrNotFound, "operator ")
	err = c.DeleteOperator(ctx, tether.OperatorName(ids[0]))
	wantCode(t, "deleted twice", err, tether.ErrNotFound, "operator ")

	// Target.
	tg, err := c.GetTarget(ctx)
	if err != nil || tg.Operator != simOperator {
		t.Errorf("GetTarget: %v, %v", tg, err)
	}
	tg, err = c.ClearTarget(ctx)
	if err != nil || tg.Operator != "" || tg.State != tetherpb.TargetState_TARGET_STATE_NO_TARGET {
		t.Errorf("ClearTarget: %v, %v", tg, err)
	}
	_, err = c.SetTarget(ctx, "operators/nobody")
	wantCode(t, "unknown target", err, tether.ErrNotFound, "")
	_, err = c.SetTarget(ctx, "sim-operator")
	wantCode(t, "bare target", err, tether.ErrInvalidArgument, "operator: ")
	if tg, err = c.SetTarget(ctx, simOperator); err != nil || tg.Operator != simOperator {
		t.Errorf("SetTarget: %v, %v", tg, err)
	}

	// Tracks: the simulator has people around (give it a moment).
	deadline := time.Now().Add(5 * time.Second)
	for {
		tr, err := c.ListTracks(ctx)
		if err != nil {
			t.Fatal(err)
		}
		if len(tr.Tracks) > 0 {
			if !strings.HasPrefix(tr.Tracks[0].Id, "tracks/") || tr.Tracks[0].Frame != "robot" {
				t.Errorf("track %v", tr.Tracks[0])
			}
			break
		}
		if time.Now().After(deadline) {
			t.Fatal("no tracks after 5 s")
		}
		time.Sleep(100 * time.Millisecond)
	}

	// Odometry: two good samples, then one without time.
	pub, err := c.PublishOdometry(ctx)
	if err != nil {
		t.Fatal(err)
	}
	now := time.Now()
	for i := 0; i < 2; i++ {
		s := &tetherpb.OdometrySample{Time: timestamppb.New(now.Add(time.Duration(i) * 20 * time.Millisecond)),
			Frame: "odom", PositionM: &tetherpb.Point2{X: 0.01 * float64(i)}, VelocityMps: &tetherpb.Point2{X: 0.5}}
		if err := pub.Send(s); err != nil {
			t.Fatal(err)
		}
	}
	if n, err := pub.Close(); err != nil || n != 2 {
		t.Errorf("PublishOdometry: accepted %d, %v", n, err)
	}
	pub, err = c.PublishOdometry(ctx)
	if err != nil {
		t.Fatal(err)
	}
	err = pub.Send(&tetherpb.OdometrySample{Frame: "odom"})
	if err == nil {
		_, err = pub.Close()
	}
	wantCode(t, "odometry without time", err, tether.ErrInvalidArgument, "sample 0: time")
}

func TestTetherdIdentity(t *testing.T) {
	_, c := startTetherd(t)
	ctx := context.Background()
	_, err := c.IdentifyImage(ctx, []byte("not an image"))
	wantCode(t, "garbage image", err, tether.ErrInvalidArgument, "image: ")
	_, err = c.UploadEnrollmentImages(ctx, "operators/nobody", [][]byte{[]byte("x")})
	if err == nil {
		t.Error("uploading for an unknown operator succeeded")
	}

	assets, ok := tetherdtest.AssetsDir()
	if !ok {
		t.Skipf("test assets not found at %s (set TETHER_ASSETS_DIR): skipping the photo checks", assets)
	}
	read := func(name string) []byte {
		data, err := os.ReadFile(filepath.Join(assets, "images", name))
		if err != nil {
			t.Skipf("asset %s: %v", name, err)
		}
		return data
	}
	resp, err := c.IdentifyImage(ctx, read("facerec_two_people.jpg"))
	if err != nil {
		t.Fatal(err)
	}
	faces := 0
	for _, p := range resp.People {
		if p.IsFace {
			faces++
		}
	}
	if faces < 2 {
		t.Errorf("%d faces in facerec_two_people.jpg, want 2: %v", faces, resp.People)
	}
	if _, err := c.CreateOperator(ctx, "go-photo", "Photo"); err != nil {
		t.Fatal(err)
	}
	op, err := c.UploadEnrollmentImages(ctx, "operators/go-photo", [][]byte{read("facerec_obama.jpg")})
	if err != nil || op.FaceTemplates < 1 || op.Name != "operators/go-photo" {
		t.Fatalf("UploadEnrollmentImages: %v, %v", op, err)
	}
	// A group photo is refused, naming the message, and nothing is stored.
	_, err = c.UploadEnrollmentImages(ctx, "operators/go-photo", [][]byte{read("facerec_two_people.jpg")})
	wantCode(t, "group photo", err, tether.ErrInvalidArgument, "message 1: image: ")
	got, err := c.GetOperator(ctx, "operators/go-photo")
	if err != nil || got.FaceTemplates != op.FaceTemplates {
		t.Errorf("after a refused upload: %v, %v (had %d face templates)", got, err, op.FaceTemplates)
	}
	// The enrolled face is recognised.
	resp, err = c.IdentifyImage(ctx, read("facerec_obama3.jpg"))
	if err != nil {
		t.Fatal(err)
	}
	found := false
	for _, p := range resp.People {
		found = found || (p.IsFace && p.Operator == "operators/go-photo")
	}
	if !found {
		t.Errorf("facerec_obama3.jpg not identified as operators/go-photo: %v", resp.People)
	}
	if err := c.DeleteOperator(ctx, "operators/go-photo"); err != nil {
		t.Error(err)
	}
}

func TestTetherdDeadlines(t *testing.T) {
	srv, _ := startTetherd(t)
	c := newClient(t, srv.Addr, tether.WithTimeout(time.Nanosecond))
	_, err := c.SystemStatus(context.Background())
	if !errors.Is(err, tether.ErrDeadlineExceeded) || !errors.Is(err, context.DeadlineExceeded) {
		t.Errorf("1 ns default deadline: %v, want ErrDeadlineExceeded", err)
	}
	ctx, cancel := context.WithTimeout(context.Background(), 5*time.Second)
	defer cancel()
	if _, err := c.SystemStatus(ctx); err != nil {
		t.Errorf("with the context's 5 s deadline: %v", err)
	}
	// A stream under a short deadline ends with the typed error.
	short, cancel2 := context.WithTimeout(context.Background(), 300*time.Millisecond)
	defer cancel2()
	n := 0
	err = c.WatchTargetPose(short, tether.StreamOptions{}, func(*tetherpb.TargetPose) error { n++; return nil })
	if !errors.Is(err, tether.ErrDeadlineExceeded) || n == 0 {
		t.Errorf("stream under 300 ms: %v after %d poses", err, n)
	}
	err = c.WatchTargetPose(ctx, tether.StreamOptions{MaxRateHz: -1}, func(*tetherpb.TargetPose) error { return nil })
	wantCode(t, "negative rate", err, tether.ErrInvalidArgument, "max_rate_hz: ")
}

func TestTetherdStreams(t *testing.T) {
	_, c := startTetherd(t)
	ctx, cancel := context.WithTimeout(context.Background(), 20*time.Second)
	defer cancel()

	// The pose stream: increasing sequence, the robot frame, the sim operator,
	// a positive definite covariance; with a rate limit, gaps.
	var poses []*tetherpb.TargetPose
	err := c.WatchTargetPose(ctx, tether.StreamOptions{IncludeSources: true}, func(p *tetherpb.TargetPose) error {
		poses = append(poses, p)
		if len(poses) == 20 {
			return tether.Stop
		}
		return nil
	})
	if err != nil {
		t.Fatal(err)
	}
	for i, p := range poses {
		cv := p.PositionCovarianceM2
		if p.Frame != "robot" || p.Operator != simOperator || cv == nil || !(cv.Xx > 0 && cv.Yy > 0 && cv.Xx*cv.Yy-cv.Xy*cv.Xy > 0) {
			t.Fatalf("pose %d: %v", i, p)
		}
		if i > 0 && p.Sequence <= poses[i-1].Sequence {
			t.Fatalf("sequence %d after %d", p.Sequence, poses[i-1].Sequence)
		}
	}
	sub := c.TargetPoses(ctx, tether.StreamOptions{MaxRateHz: 5})
	var seqs []uint64
	for p := range sub.C {
		if seqs = append(seqs, p.Sequence); len(seqs) == 3 {
			sub.Cancel()
		}
	}
	if err := sub.Err(); err != nil || len(seqs) < 3 || seqs[2]-seqs[1] < 2 {
		t.Errorf("5 Hz: sequences %v, %v", seqs, err)
	}

	// Clearing the target: the stream goes on with NO_TARGET.
	if _, err := c.ClearTarget(ctx); err != nil {
		t.Fatal(err)
	}
	err = c.WatchTargetPose(ctx, tether.StreamOptions{}, func(p *tetherpb.TargetPose) error {
		if p.State == tetherpb.TargetState_TARGET_STATE_NO_TARGET {
			return tether.Stop
		}
		return nil
	})
	if err != nil {
		t.Errorf("no NO_TARGET pose after ClearTarget: %v", err)
	}
	if _, err := c.SetTarget(ctx, simOperator); err != nil {
		t.Fatal(err)
	}

	// Tracks: a snapshot first.
	var events []*tetherpb.StreamTracksResponse
	err = c.WatchTracks(ctx, tether.StreamOptions{}, func(m *tetherpb.StreamTracksResponse) error {
		events = append(events, m)
		if len(events) == 3 {
			return tether.Stop
		}
		return nil
	})
	if err != nil || len(events) != 3 || events[0].GetSnapshot() == nil {
		t.Errorf("tracks stream: %v, %v", events, err)
	}
}

// The stream survives tetherd being killed and restarted on the same port,
// then a graceful shutdown (UNAVAILABLE "server is shutting down") and restart.
func TestTetherdStreamReconnects(t *testing.T) {
	srv, c := startTetherd(t)
	ctx, cancel := context.WithTimeout(context.Background(), 40*time.Second)
	defer cancel()

	var mu sync.Mutex
	var events []tether.ReconnectEvent
	type got struct {
		seq   uint64
		epoch int
	}
	epoch := 0 // bumped by the test around each restart
	var poses []got
	phase := make(chan int, 10) // the epoch of each pose, signalled when 10 of that epoch came
	counts := map[int]int{}
	fast := tether.Backoff{Initial: 50 * time.Millisecond, Max: 400 * time.Millisecond, Multiplier: 2, Jitter: 0.1}
	done := make(chan error, 1)
	go func() {
		done <- c.WatchTargetPose(ctx, tether.StreamOptions{Backoff: &fast,
			OnReconnect: func(e tether.ReconnectEvent) { mu.Lock(); events = append(events, e); mu.Unlock() }},
			func(p *tetherpb.TargetPose) error {
				mu.Lock()
				defer mu.Unlock()
				poses = append(poses, got{p.Sequence, epoch})
				if counts[epoch]++; counts[epoch] == 10 {
					phase <- epoch
				}
				return nil
			})
	}()
	wait := func(want int) {
		t.Helper()
		select {
		case e := <-phase:
			if e != want {
				t.Fatalf("10 poses of epoch %d, want %d", e, want)
			}
		case err := <-done:
			t.Fatalf("the watch ended: %v", err)
		case <-ctx.Done():
			t.Fatalf("no 10 poses of epoch %d in time (tetherd log:\n%s)", want, srv.Log())
		}
	}
	wait(0)

	// 1: SIGKILL, a short outage, restart on the same port.
	srv.Kill()
	mu.Lock()
	epoch = 1
	mu.Unlock()
	time.Sleep(300 * time.Millisecond)
	srv.Restart()
	wait(1)

	// 2: SIGTERM (the stream ends with UNAVAILABLE), restart.
	srv.Stop()
	mu.Lock()
	epoch = 2
	mu.Unlock()
	srv.Restart()
	wait(2)
	cancel()
	if err := <-done; !errors.Is(err, tether.ErrCanceled) {
		t.Errorf("after cancel: %v, want ErrCanceled", err)
	}

	mu.Lock()
	defer mu.Unlock()
	if len(events) < 2 {
		t.Fatalf("%d reconnect events, want at least 2", len(events))
	}
	shutdown := false
	for _, e := range events {
		if !errors.Is(e.Err, tether.ErrUnavailable) {
			t.Errorf("reconnect after %v, want UNAVAILABLE", e.Err)
		}
		var te *tether.Error
		if errors.As(e.Err, &te) && strings.Contains(te.Message, "shutting down") {
			shutdown = true
		}
	}
	if !shutdown {
		t.Errorf("no reconnect event says the server was shutting down: %+v", events)
	}
	// Each restarted server counts its sequence afresh.
	first := map[int]uint64{}
	for _, p := range poses {
		if _, ok := first[p.epoch]; !ok {
			first[p.epoch] = p.seq
		}
	}
	t.Logf("%d poses; first sequence per server: %v; %d reconnect events", len(poses), first, len(events))
}

// A controller on the robot's own computer: the pose stream over tetherd's
// Unix socket (service.unix_socket) as over TCP.
func TestTetherdOverUnixSocket(t *testing.T) {
	dir := t.TempDir()
	sock := filepath.Join(dir, "tetherd.sock")
	cfg := filepath.Join(dir, "tetherd.yaml")
	if err := os.WriteFile(cfg, []byte("service:\n  unix_socket: "+sock+"\n"), 0o600); err != nil {
		t.Fatal(err)
	}
	tetherdtest.Start(t, "--config", cfg)
	c := newClient(t, "unix:"+sock, tether.WithTimeout(5*time.Second))
	ctx, cancel := context.WithTimeout(context.Background(), 10*time.Second)
	defer cancel()
	if err := c.WaitReady(ctx); err != nil {
		t.Fatalf("tetherd at unix:%s: %v", sock, err)
	}
	var seqs []uint64
	err := c.WatchTargetPose(ctx, tether.StreamOptions{}, func(p *tetherpb.TargetPose) error {
		if p.Frame != "robot" || p.Operator != simOperator {
			t.Fatalf("pose %v", p)
		}
		if seqs = append(seqs, p.Sequence); len(seqs) == 5 {
			return tether.Stop
		}
		return nil
	})
	if err != nil || len(seqs) != 5 || seqs[4] <= seqs[0] {
		t.Fatalf("poses over the Unix socket: sequences %v, %v", seqs, err)
	}
}
