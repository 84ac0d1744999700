package main

import (
	"context"
	"regexp"
	"strconv"
	"strings"
	"testing"
	"time"

	tether "tether.dev/tether/clients/go"
	"tether.dev/tether/clients/go/internal/tetherdtest"
)

var line = regexp.MustCompile(`^v=(-?[0-9.]+) w=(-?[0-9.]+) state=(\w+) range=[0-9.]+ bearing=-?[0-9.]+ a95=[0-9.+Inf]+ scale=[0-9.]+ reason="([^"]*)" seq=\d+$`)

type cmdLine struct {
	v, w          float64
	state, reason string
}

func runFollow(t *testing.T, args ...string) []cmdLine {
	t.Helper()
	var out, errs strings.Builder
	ctx, cancel := context.WithTimeout(context.Background(), 20*time.Second)
	defer cancel()
	if rc := run(ctx, args, &out, &errs); rc != 0 {
		t.Fatalf("follow %v: exit %d\nstderr: %s", args, rc, errs.String())
	}
	lines := strings.Split(strings.TrimSpace(out.String()), "\n")
	if last := lines[len(lines)-1]; last != "v=0.000 w=0.000 reason=exit" {
		t.Errorf("last line %q, want the exit stop", last)
	}
	var cmds []cmdLine
	for _, l := range lines[:len(lines)-1] {
		m := line.FindStringSubmatch(l)
		if m == nil {
			t.Fatalf("unexpected line %q", l)
		}
		v, _ := strconv.ParseFloat(m[1], 64)
		w, _ := strconv.ParseFloat(m[2], 64)
		cmds = append(cmds, cmdLine{v, w, m[3], m[4]})
	}
	return cmds
}

func TestFollowAgainstTetherd(t *testing.T) {
	srv := tetherdtest.Start(t)
	c, err := tether.New(srv.Addr)
	if err != nil {
		t.Fatal(err)
	}
	defer c.Close()
	ctx := context.Background()
	if err := c.WaitReady(ctx); err != nil {
		t.Fatal(err)
	}

	// Following the simulated operator: the robot moves, within its limits.
	cmds := runFollow(t, "--target", srv.Addr, "--count", "25", "--rate", "50", "--max-speed", "0.8")
	if len(cmds) != 25 {
		t.Fatalf("%d commands, want 25", len(cmds))
	}
	moved := false
	for _, c := range cmds {
		if c.v > 0.8+1e-9 || c.v < -0.3-1e-9 || c.w > 1.5+1e-9 || c.w < -1.5-1e-9 {
			t.Errorf("command out of limits: %+v", c)
		}
		moved = moved || c.v != 0 || c.w != 0
	}
	if !moved {
		t.Errorf("never moved while following: %+v", cmds)
	}

	// No target: every command is a stop.
	if _, err := c.ClearTarget(ctx); err != nil {
		t.Fatal(err)
	}
	cmds = runFollow(t, "--target", srv.Addr, "--count", "10", "--rate", "50")
	for _, c := range cmds[3:] { // the first ones may predate the first pose
		if c.v != 0 || c.w != 0 || c.state != "NO_TARGET" || c.reason != "stop: NO_TARGET" {
			t.Errorf("with no target: %+v", c)
		}
	}
	if _, err := c.SetTarget(ctx, "operators/sim-operator"); err != nil {
		t.Fatal(err)
	}
}

func TestFollowFlags(t *testing.T) {
	var out, errs strings.Builder
	if rc := run(context.Background(), []string{"--rate", "0"}, &out, &errs); rc != 2 {
		t.Errorf("--rate 0: exit %d, want 2", rc)
	}
	if rc := run(context.Background(), []string{"--token", "x"}, &out, &errs); rc != 2 || !strings.Contains(errs.String(), "TLS") {
		t.Errorf("a token without TLS: exit %d, stderr %q", rc, errs.String())
	}
}
