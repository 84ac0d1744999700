package conformance

import (
	"context"
	"encoding/json"
	"errors"
	"path/filepath"
	"strings"
	"testing"
	"time"

	"google.golang.org/grpc/codes"
	"google.golang.org/grpc/status"
	"google.golang.org/protobuf/proto"

	tether "tether.dev/tether/clients/go"
	"tether.dev/tether/clients/go/internal/tetherdtest"
	"tether.dev/tether/clients/go/tetherpb"
)

func casesFile() string {
	return filepath.Join(tetherdtest.SourceDir(), "clients", "conformance", "cases.json")
}

// Every case of the shared file, through the Go client, against tetherd.
func TestCasesAgainstTetherd(t *testing.T) {
	file, err := Load(casesFile())
	if err != nil {
		t.Fatal(err)
	}
	srv := tetherdtest.Start(t)
	c, err := tether.New(srv.Addr)
	if err != nil {
		t.Fatal(err)
	}
	defer c.Close()
	ctx, cancel := context.WithTimeout(context.Background(), 10*time.Second)
	defer cancel()
	if err := c.WaitReady(ctx); err != nil {
		t.Fatal(err)
	}
	assets, ok := tetherdtest.AssetsDir()
	r := &Runner{Client: c, Assets: assets, AssetsOK: ok}
	var out strings.Builder
	results := r.RunAll(context.Background(), file, &out)
	t.Logf("conformance (assets %s, found %v):\n%s", assets, ok, out.String())
	if len(results) != len(file.Cases) {
		t.Fatalf("%d results for %d cases", len(results), len(file.Cases))
	}
	for _, res := range results {
		if res.Outcome == Fail {
			t.Errorf("%s", res)
		}
		if res.Outcome == Skip && ok {
			t.Errorf("skipped although the assets are there: %s", res)
		}
	}
}

func expect(t *testing.T, js string) map[string]json.RawMessage {
	t.Helper()
	var m map[string]json.RawMessage
	if err := json.Unmarshal([]byte(js), &m); err != nil {
		t.Fatal(err)
	}
	return m
}

func poses(seqs ...uint64) []proto.Message {
	var out []proto.Message
	for _, q := range seqs {
		out = append(out, &tetherpb.TargetPose{Sequence: q, Frame: "robot",
			PositionM:            &tetherpb.Point2{X: 2, Y: 0.5},
			PositionCovarianceM2: &tetherpb.Covariance2{Xx: 0.01, Xy: 0.001, Yy: 0.02}})
	}
	return out
}

func TestExpectations(t *testing.T) {
	r := &Runner{Run: "abc"}
	target := outcome{msg: &tetherpb.Target{Operator: "operators/x-abc", State: tetherpb.TargetState_TARGET_STATE_TRACKING}}
	flat := poses(1, 2)
	flat[1].(*tetherpb.TargetPose).PositionCovarianceM2 = &tetherpb.Covariance2{Xx: 1, Xy: 1, Yy: 1}
	// A pose while searching has neither a position nor a covariance.
	searching := append(poses(1), &tetherpb.TargetPose{Sequence: 2, Frame: "robot"})
	for i, tc := range []struct {
		expect string
		o      outcome
		err    error
		ok     bool
	}{
		{`{"ok": true, "fields": {"operator": "operators/x-${run}", "state": "TARGET_STATE_TRACKING"}}`, target, nil, true},
		{`{"ok": true, "fields": {"state": 1}}`, target, nil, true},
		{`{"ok": true, "fields": {"state": "TARGET_STATE_LOST"}}`, target, nil, false},
		{`{"ok": true, "fields": {"operator": ""}}`, target, nil, false},
		{`{"ok": true, "fields": {"no_such_field": 1}}`, target, nil, false},
		{`{"ok": true}`, target, errors.New("boom"), false},
		{`{"error": "NOT_FOUND"}`, target, nil, false},
		{`{"error": "NOT_FOUND"}`, outcome{}, &tether.Error{Code: codes.NotFound, Message: "x"}, true},
		{`{"error": "NOT_FOUND"}`, outcome{}, &tether.Error{Code: codes.AlreadyExists, Message: "x"}, false},
		{`{"error": "NOT_FOUND"}`, outcome{}, status.Error(codes.NotFound, "untyped"), false},
		{`{"error": "INVALID_ARGUMENT", "message_starts_with": "name: "}`, outcome{},
			&tether.Error{Code: codes.InvalidArgument, Message: "name: bad"}, true},
		{`{"error": "INVALID_ARGUMENT", "message_starts_with": "name: "}`, outcome{},
			&tether.Error{Code: codes.InvalidArgument, Message: "operator: bad"}, false},
		{`{"ok": true, "fields": {"face_templates": 2}}`, outcome{msg: &tetherpb.Operator{FaceTemplates: 2}}, nil, true},
		{`{"ok": true, "min_face_templates": 3}`, outcome{msg: &tetherpb.Operator{FaceTemplates: 2}}, nil, false},
		{`{"ok": true, "min_messages": 2, "increasing": "sequence", "min_sequence_step": 5}`,
			outcome{stream: poses(1, 7, 9)}, nil, true},
		{`{"ok": true, "min_messages": 4}`, outcome{stream: poses(1, 7, 9)}, nil, false},
		{`{"ok": true, "increasing": "sequence"}`, outcome{stream: poses(1, 7, 7)}, nil, false},
		{`{"ok": true, "min_sequence_step": 3}`, outcome{stream: poses(1, 2, 3)}, nil, false},
		{`{"ok": true, "fields_every": {"frame": "robot"}}`, outcome{stream: poses(1, 2)}, nil, true},
		{`{"ok": true, "fields_every": {"frame": "odom"}}`, outcome{stream: poses(1, 2)}, nil, false},
		{`{"ok": true, "covariance_positive_definite": true}`, outcome{stream: poses(1, 2)}, nil, true},
		{`{"ok": true, "covariance_positive_definite": true}`, outcome{stream: flat}, nil, false},
		{`{"ok": true, "covariance_positive_definite": true}`, outcome{stream: searching}, nil, true},
		{`{"ok": true, "covariance_positive_definite": true}`, outcome{stream: poses(1)[:0]}, nil, false},
		{`{"ok": true, "contains_operator": "operators/a"}`,
			outcome{operator: []*tetherpb.Operator{{Name: "operators/b"}, {Name: "operators/a"}}}, nil, true},
		{`{"ok": true, "contains_operator": "operators/c"}`,
			outcome{operator: []*tetherpb.Operator{{Name: "operators/b"}}}, nil, false},
		{`{"ok": true, "min_tracks": 1}`, outcome{msg: &tetherpb.ListTracksResponse{}}, nil, false},
		{`{"ok": true, "min_faces": 1}`, outcome{msg: &tetherpb.IdentifyImageResponse{
			People: []*tetherpb.IdentifiedPerson{{IsFace: false}, {IsFace: true}}}}, nil, true},
	} {
		err := r.check(expect(t, tc.expect), tc.o, tc.err)
		if (err == nil) != tc.ok {
			t.Errorf("case %d %s: check gave %v, want ok=%v", i, tc.expect, err, tc.ok)
		}
	}
	// An expectation this runner does not know fails the step (never a silent pass).
	err := r.step(context.Background(), Step{Op: "system_status", Expect: expect(t, `{"ok": true, "brand_new": 1}`)})
	if err == nil || !strings.Contains(err.Error(), "brand_new") {
		t.Errorf("unknown expectation: %v", err)
	}
	if err := r.step(context.Background(), Step{Op: "fly"}); err == nil {
		t.Error("an unknown op should fail")
	}
	// ${run} reaches nested arguments.
	got := r.substitute(map[string]any{"a": []any{"x-${run}"}}).(map[string]any)["a"].([]any)[0]
	if got != "x-abc" {
		t.Errorf("substitute: %v", got)
	}
	if tok := RunToken(); strings.Trim(tok, "abcdefghijklmnopqrstuvwxyz0123456789") != "" {
		t.Errorf("RunToken %q has characters other than a-z0-9", tok)
	}
}
