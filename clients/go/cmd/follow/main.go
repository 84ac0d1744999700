// Command follow is an example AGV follow controller: it streams the
// followed operator's pose from tetherd and prints, at a fixed rate, the
// velocity command (linear v [m/s], angular w [rad/s]) the package follow
// control law gives, one line per command:
//
//	v=0.412 w=-0.103 state=TRACKING range=2.31 bearing=-0.06 a95=0.12 scale=1.00 reason=follow seq=123
//
// It keeps --distance to the operator, turns toward them, slows down as the
// 95 % ellipse grows and ramps down to a stop when the tracker is not
// following (LOST, NO_TARGET, SEARCHING, COASTING) or no fresh pose has come
// for --stale. The stream reconnects by itself; the last line on exit is a
// stop (v=0 w=0).
//
//	follow --target 127.0.0.1:50051 --distance 1.2 [--count 100]
//	follow --target robot:50051 --ca ca.pem --cert me.pem --key me.key --token $TOKEN
package main

import (
	"context"
	"flag"
	"fmt"
	"io"
	"math"
	"os"
	"os/signal"
	"sync"
	"syscall"
	"time"

	tether "tether.dev/tether/clients/go"
	"tether.dev/tether/clients/go/follow"
	"tether.dev/tether/clients/go/tetherpb"
)

func main() {
	ctx, stop := signal.NotifyContext(context.Background(), os.Interrupt, syscall.SIGTERM)
	defer stop()
	os.Exit(run(ctx, os.Args[1:], os.Stdout, os.Stderr))
}

func run(ctx context.Context, argv []string, stdout, stderr io.Writer) int {
	fs := flag.NewFlagSet("follow", flag.ContinueOnError)
	fs.SetOutput(stderr)
	target := fs.String("target", "127.0.0.1:50051", "tetherd address HOST:PORT")
	ca := fs.String("ca", "", "CA certificate (PEM) to connect with TLS")
	cert := fs.String("cert", "", "client certificate (PEM), for mutual TLS")
	key := fs.String("key", "", "client key (PEM), for mutual TLS")
	tlsOn := fs.Bool("tls", false, "TLS with the system's CA roots (implied by --ca)")
	token := fs.String("token", os.Getenv("TETHER_TOKEN"), "bearer token (default $TETHER_TOKEN)")
	p := follow.DefaultParams
	fs.Float64Var(&p.Distance, "distance", p.Distance, "following distance [m]")
	fs.Float64Var(&p.MaxLinear, "max-speed", p.MaxLinear, "forward speed limit [m/s]")
	fs.Float64Var(&p.MaxReverse, "max-reverse", p.MaxReverse, "backing-up speed limit [m/s]")
	fs.BoolVar(&p.NoReverse, "no-reverse", false, "never back up")
	fs.Float64Var(&p.MaxAngular, "max-turn", p.MaxAngular, "turn rate limit [rad/s]")
	fs.Float64Var(&p.ConfidentAxis, "confident-axis", p.ConfidentAxis, "95 % semi-major axis up to which full speed [m]")
	fs.Float64Var(&p.StopAxis, "stop-axis", p.StopAxis, "95 % semi-major axis from which no motion [m]")
	rate := fs.Float64("rate", 20, "command rate [Hz]")
	streamRate := fs.Float64("stream-rate", 0, "max_rate_hz of the pose stream (0 = every update)")
	stale := fs.Duration("stale", 500*time.Millisecond, "stop when the newest pose is older than this")
	count := fs.Int("count", 0, "exit after this many commands (0 = until interrupted)")
	if err := fs.Parse(argv); err != nil {
		return 2
	}
	if !(*rate > 0) {
		fmt.Fprintln(stderr, "follow: --rate must be > 0")
		return 2
	}

	var opts []tether.Option
	if *ca != "" || *cert != "" || *tlsOn {
		opts = append(opts, tether.WithTLSFiles(*ca, *cert, *key))
	}
	if *token != "" {
		opts = append(opts, tether.WithBearerToken(*token))
	}
	client, err := tether.New(*target, opts...)
	if err != nil {
		fmt.Fprintln(stderr, "follow:", err)
		return 2
	}
	defer client.Close()

	ctx, cancel := context.WithCancel(ctx)
	defer cancel()

	var mu sync.Mutex
	var latest *tetherpb.TargetPose
	var latestAt time.Time
	watchDone := make(chan error, 1)
	go func() {
		watchDone <- client.WatchTargetPose(ctx, tether.StreamOptions{
			MaxRateHz:    *streamRate,
			StallTimeout: 2 * time.Second,
			OnReconnect: func(e tether.ReconnectEvent) {
				fmt.Fprintf(stderr, "follow: stream: %v; resubscribing in %v (attempt %d)\n",
					e.Err, e.Delay.Round(time.Millisecond), e.Attempt)
			},
		}, func(pose *tetherpb.TargetPose) error {
			mu.Lock()
			latest, latestAt = pose, time.Now()
			mu.Unlock()
			return nil
		})
	}()

	period := time.Duration(float64(time.Second) / *rate)
	ticker := time.NewTicker(period)
	defer ticker.Stop()
	var cmd follow.Command
	last := time.Now()
	exit := 0
loop:
	for n := 0; *count == 0 || n < *count; n++ {
		select {
		case <-ctx.Done():
			break loop
		case err := <-watchDone:
			// Only a non-retryable failure ends the watch before ctx does.
			fmt.Fprintln(stderr, "follow:", err)
			exit = 1
			break loop
		case now := <-ticker.C:
			mu.Lock()
			pose, at := latest, latestAt
			mu.Unlock()
			t := follow.FromPose(pose)
			if pose == nil || now.Sub(at) > *stale {
				t.Valid = false
			}
			cmd = follow.Step(p, cmd, t, now.Sub(last).Seconds())
			last = now
			printCommand(stdout, cmd, pose, t)
		}
	}
	// Whatever happened, the last word is a stop.
	fmt.Fprintf(stdout, "v=%.3f w=%.3f reason=exit\n", 0.0, 0.0)
	return exit
}

func printCommand(w io.Writer, c follow.Command, pose *tetherpb.TargetPose, t follow.Target) {
	state := "NONE"
	var seq uint64
	if pose != nil {
		state = trimState(pose.State.String())
		seq = pose.Sequence
	}
	fmt.Fprintf(w, "v=%.3f w=%.3f state=%s range=%.2f bearing=%.2f a95=%.2f scale=%.2f reason=%q seq=%d\n",
		c.V, c.W, state, math.Hypot(t.X, t.Y), math.Atan2(t.Y, t.X),
		follow.SemiMajor95(t.Cxx, t.Cxy, t.Cyy), c.Scale, c.Reason, seq)
}

func trimState(s string) string {
	const prefix = "TARGET_STATE_"
	if len(s) > len(prefix) && s[:len(prefix)] == prefix {
		return s[len(prefix):]
	}
	return s
}
