// Package conformance runs the shared client conformance cases
// (clients/conformance/cases.json, described in its README.md) through the
// public API of package tether.
package conformance

import (
	"context"
	"crypto/rand"
	"encoding/base64"
	"encoding/json"
	"errors"
	"fmt"
	"io"
	"math"
	"math/big"
	"os"
	"path/filepath"
	"sort"
	"strings"
	"time"

	"google.golang.org/protobuf/proto"
	"google.golang.org/protobuf/reflect/protoreflect"

	tether "tether.dev/tether/clients/go"
	"tether.dev/tether/clients/go/tetherpb"
)

// File is cases.json.
type File struct {
	Format string `json:"format"`
	Cases  []Case `json:"cases"`
}

// Case is one named list of steps.
type Case struct {
	Name           string `json:"name"`
	RequiresAssets bool   `json:"requires_assets"`
	Steps          []Step `json:"steps"`
}

// Step is one operation and what it must give.
type Step struct {
	Op     string                     `json:"op"`
	Args   map[string]any             `json:"args"`
	Expect map[string]json.RawMessage `json:"expect"`
}

// Load reads a cases file.
func Load(path string) (*File, error) {
	data, err := os.ReadFile(path)
	if err != nil {
		return nil, err
	}
	var f File
	dec := json.NewDecoder(strings.NewReader(string(data)))
	dec.UseNumber()
	if err := dec.Decode(&f); err != nil {
		return nil, fmt.Errorf("%s: %w", path, err)
	}
	if len(f.Cases) == 0 {
		return nil, fmt.Errorf("%s: no cases", path)
	}
	return &f, nil
}

// Outcome of one case.
type Outcome string

const (
	Pass Outcome = "PASS"
	Fail Outcome = "FAIL"
	Skip Outcome = "SKIP"
)

// Result of one case.
type Result struct {
	Name    string
	Outcome Outcome
	Reason  string // for FAIL and SKIP
}

// String is the runner's output line: "PASS name", "FAIL name: reason".
func (r Result) String() string {
	if r.Reason == "" {
		return fmt.Sprintf("%s %s", r.Outcome, r.Name)
	}
	return fmt.Sprintf("%s %s: %s", r.Outcome, r.Name, r.Reason)
}

// Runner runs cases against one server.
type Runner struct {
	Client *tether.Client
	// Assets is the assets directory; AssetsOK false skips the cases that need it.
	Assets   string
	AssetsOK bool
	// Run replaces ${run}; "" = a fresh random token.
	Run string
	// Watchdog bounds any step that has no deadline_s of its own (default 30 s).
	Watchdog time.Duration
}

// RunToken is a token of lower-case letters and digits unique to a run.
func RunToken() string {
	const alphabet = "abcdefghijklmnopqrstuvwxyz0123456789"
	b := make([]byte, 8)
	for i := range b {
		n, err := rand.Int(rand.Reader, big.NewInt(int64(len(alphabet))))
		if err != nil {
			panic(err)
		}
		b[i] = alphabet[n.Int64()]
	}
	return fmt.Sprintf("g%s%x", b, time.Now().Unix()%(1<<20))
}

// RunAll runs every case in order, writing one line per case to out (when
// non-nil), and returns the results.
func (r *Runner) RunAll(ctx context.Context, f *File, out io.Writer) []Result {
	if r.Run == "" {
		r.Run = RunToken()
	}
	var results []Result
	for _, c := range f.Cases {
		res := r.RunCase(ctx, c)
		if out != nil {
			fmt.Fprintln(out, res.String())
		}
		results = append(results, res)
	}
	return results
}

// RunCase runs one case.
func (r *Runner) RunCase(ctx context.Context, c Case) Result {
	if r.Run == "" {
		r.Run = RunToken()
	}
	if c.RequiresAssets && !r.AssetsOK {
		return Result{c.Name, Skip, fmt.Sprintf("needs the test assets, not found at %q (set TETHER_ASSETS_DIR or --assets)", r.Assets)}
	}
	for i, s := range c.Steps {
		if err := r.step(ctx, s); err != nil {
			return Result{c.Name, Fail, fmt.Sprintf("step %d (%s): %v", i+1, s.Op, err)}
		}
	}
	return Result{c.Name, Pass, ""}
}

// outcome is what one operation produced.
type outcome struct {
	msg      proto.Message   // unary response
	stream   []proto.Message // streamed messages
	operator []*tetherpb.Operator
}

func (r *Runner) step(ctx context.Context, s Step) error {
	args := map[string]any{}
	for k, v := range s.Args {
		args[k] = r.substitute(v)
	}
	// Validate the expectation keys first: an unknown one must not pass silently.
	for k := range s.Expect {
		switch k {
		case "ok", "error", "message_starts_with", "fields", "fields_every", "contains_operator",
			"min_tracks", "min_faces", "min_face_templates", "min_messages", "increasing",
			"min_sequence_step", "covariance_positive_definite":
		default:
			return fmt.Errorf("unknown expectation %q", k)
		}
	}
	var cancel context.CancelFunc
	if d, ok := number(args["deadline_s"]); ok {
		ctx, cancel = context.WithTimeout(ctx, time.Duration(d*float64(time.Second)))
	} else {
		w := r.Watchdog
		if w <= 0 {
			w = 30 * time.Second
		}
		// Unary calls keep the client's default deadline; this only bounds streams.
		ctx, cancel = context.WithCancel(ctx)
		t := time.AfterFunc(w, cancel)
		defer t.Stop()
	}
	defer cancel()

	out, err := r.do(ctx, s.Op, args)
	if errors.Is(err, errUsage) {
		return err
	}
	return r.check(s.Expect, out, err)
}

var errUsage = errors.New("bad case")

func usage(format string, a ...any) error {
	return fmt.Errorf("%w: %s", errUsage, fmt.Sprintf(format, a...))
}

func (r *Runner) do(ctx context.Context, op string, args map[string]any) (outcome, error) {
	c := r.Client
	str := func(k string) string { s, _ := args[k].(string); return s }
	var o outcome
	var err error
	switch op {
	case "system_status":
		o.msg, err = c.SystemStatus(ctx)
	case "list_operators":
		// Every page, page_size operators per call (0 = the server's default).
		ps, _ := number(args["page_size"])
		o.operator, err = c.AllOperators(ctx, int32(ps))
	case "create_operator":
		o.msg, err = c.CreateOperator(ctx, str("operator_id"), str("display_name"))
	case "get_operator":
		o.msg, err = c.GetOperator(ctx, str("name"))
	case "delete_operator":
		err = c.DeleteOperator(ctx, str("name"))
	case "set_target":
		o.msg, err = c.SetTarget(ctx, str("operator"))
	case "get_target":
		o.msg, err = c.GetTarget(ctx)
	case "clear_target":
		o.msg, err = c.ClearTarget(ctx)
	case "list_tracks":
		o.msg, err = c.ListTracks(ctx)
	case "watch_target_pose":
		count, ok := number(args["count"])
		if !ok || count < 1 {
			return o, usage("watch_target_pose needs count >= 1")
		}
		rate, _ := number(args["max_rate_hz"])
		sources, _ := args["include_sources"].(bool)
		err = c.WatchTargetPose(ctx, tether.StreamOptions{MaxRateHz: rate, IncludeSources: sources, NoReconnect: true},
			func(p *tetherpb.TargetPose) error {
				o.stream = append(o.stream, p)
				if len(o.stream) >= int(count) {
					return tether.Stop
				}
				return nil
			})
	case "identify_image":
		img, ierr := r.image(args)
		if ierr != nil {
			return o, ierr
		}
		o.msg, err = c.IdentifyImage(ctx, img)
	case "upload_enrollment_images":
		var images [][]byte
		list, _ := args["image_assets"].([]any)
		for _, a := range list {
			p, _ := a.(string)
			img, ierr := r.asset(p)
			if ierr != nil {
				return o, ierr
			}
			images = append(images, img)
		}
		o.msg, err = c.UploadEnrollmentImages(ctx, str("name"), images)
	default:
		return o, usage("unknown op %q", op)
	}
	if o.msg != nil && isNilMessage(o.msg) {
		o.msg = nil
	}
	return o, err
}

func isNilMessage(m proto.Message) bool { return m == nil || !m.ProtoReflect().IsValid() }

func (r *Runner) image(args map[string]any) ([]byte, error) {
	if b64, ok := args["image_base64"].(string); ok {
		img, err := base64.StdEncoding.DecodeString(b64)
		if err != nil {
			return nil, usage("image_base64: %v", err)
		}
		return img, nil
	}
	if p, ok := args["image_asset"].(string); ok {
		return r.asset(p)
	}
	return nil, usage("identify_image needs image_base64 or image_asset")
}

func (r *Runner) asset(rel string) ([]byte, error) {
	if rel == "" {
		return nil, usage("empty asset path")
	}
	data, err := os.ReadFile(filepath.Join(r.Assets, filepath.FromSlash(rel)))
	if err != nil {
		return nil, usage("asset: %v", err)
	}
	return data, nil
}

func (r *Runner) substitute(v any) any {
	switch t := v.(type) {
	case string:
		return strings.ReplaceAll(t, "${run}", r.Run)
	case []any:
		out := make([]any, len(t))
		for i, e := range t {
			out[i] = r.substitute(e)
		}
		return out
	case map[string]any:
		out := map[string]any{}
		for k, e := range t {
			out[k] = r.substitute(e)
		}
		return out
	}
	return v
}

// ---------------------------------------------------------------- expectations

func (r *Runner) check(expect map[string]json.RawMessage, o outcome, callErr error) error {
	get := func(k string) (any, bool) {
		raw, ok := expect[k]
		if !ok {
			return nil, false
		}
		var v any
		dec := json.NewDecoder(strings.NewReader(string(raw)))
		dec.UseNumber()
		if err := dec.Decode(&v); err != nil {
			return nil, false
		}
		return r.substitute(v), true
	}

	if want, ok := get("error"); ok {
		code, _ := want.(string)
		if callErr == nil {
			return fmt.Errorf("succeeded, want %s", code)
		}
		var te *tether.Error
		if !errors.As(callErr, &te) {
			return fmt.Errorf("error is not a *tether.Error: %T %v", callErr, callErr)
		}
		if got := tether.CodeName(te.Code); got != code {
			return fmt.Errorf("error %s (%s), want %s", got, te.Message, code)
		}
		if !errors.Is(callErr, tether.Sentinel(te.Code)) {
			return fmt.Errorf("errors.Is(err, the %s sentinel) is false", code)
		}
		if p, ok := get("message_starts_with"); ok {
			prefix, _ := p.(string)
			if !strings.HasPrefix(te.Message, prefix) {
				return fmt.Errorf("message %q does not start with %q", te.Message, prefix)
			}
		}
		return nil
	}
	if callErr != nil {
		return fmt.Errorf("failed: %v", callErr)
	}
	if ok, present := get("ok"); present && ok != true {
		return usage("expect.ok must be true")
	}

	if f, ok := get("fields"); ok {
		fields, _ := f.(map[string]any)
		if o.msg == nil {
			return fmt.Errorf("no response message to check fields on")
		}
		if err := matchFields(o.msg, fields); err != nil {
			return err
		}
	}
	if f, ok := get("fields_every"); ok {
		fields, _ := f.(map[string]any)
		for i, m := range o.stream {
			if err := matchFields(m, fields); err != nil {
				return fmt.Errorf("message %d: %v", i, err)
			}
		}
	}
	if n, ok := get("contains_operator"); ok {
		name, _ := n.(string)
		found := false
		var names []string
		for _, op := range o.operator {
			names = append(names, op.Name)
			found = found || op.Name == name
		}
		if !found {
			return fmt.Errorf("%s not among %d operators %v", name, len(names), names)
		}
	}
	if n, ok := intExpect(get, "min_tracks"); ok {
		resp, _ := o.msg.(*tetherpb.ListTracksResponse)
		if resp == nil || len(resp.Tracks) < n {
			return fmt.Errorf("%d tracks, want at least %d", len(resp.GetTracks()), n)
		}
	}
	if n, ok := intExpect(get, "min_faces"); ok {
		resp, _ := o.msg.(*tetherpb.IdentifyImageResponse)
		faces := 0
		for _, p := range resp.GetPeople() {
			if p.IsFace {
				faces++
			}
		}
		if faces < n {
			return fmt.Errorf("%d faces (%d people), want at least %d", faces, len(resp.GetPeople()), n)
		}
	}
	if n, ok := intExpect(get, "min_face_templates"); ok {
		op, _ := o.msg.(*tetherpb.Operator)
		if op == nil || int(op.FaceTemplates) < n {
			return fmt.Errorf("%d face templates, want at least %d", op.GetFaceTemplates(), n)
		}
	}
	if n, ok := intExpect(get, "min_messages"); ok && len(o.stream) < n {
		return fmt.Errorf("%d messages, want at least %d", len(o.stream), n)
	}
	if f, ok := get("increasing"); ok {
		field, _ := f.(string)
		prev := -math.MaxFloat64
		for i, m := range o.stream {
			v, ok := numericField(m, field)
			if !ok {
				return fmt.Errorf("message %d has no numeric field %q", i, field)
			}
			if i > 0 && !(v > prev) {
				return fmt.Errorf("%s not increasing: %v then %v", field, prev, v)
			}
			prev = v
		}
	}
	if n, ok := get("min_sequence_step"); ok {
		step, _ := number(n)
		best := 0.0
		var seqs []uint64
		for i, m := range o.stream {
			p, _ := m.(*tetherpb.TargetPose)
			seqs = append(seqs, p.GetSequence())
			if i > 0 {
				best = math.Max(best, float64(p.GetSequence())-float64(seqs[i-1]))
			}
		}
		if best < step {
			return fmt.Errorf("largest sequence step %v (sequences %v), want at least %v", best, seqs, step)
		}
	}
	if v, ok := get("covariance_positive_definite"); ok && v == true {
		// A pose without a position (searching, lost) has no covariance.
		positioned := 0
		for i, m := range o.stream {
			p, _ := m.(*tetherpb.TargetPose)
			if p.GetPositionM() == nil {
				continue
			}
			positioned++
			c := p.GetPositionCovarianceM2()
			if c == nil || !(c.Xx > 0 && c.Yy > 0 && c.Xx*c.Yy-c.Xy*c.Xy > 0) {
				return fmt.Errorf("message %d: position_covariance_m2 %v is not positive definite", i, c)
			}
		}
		if positioned == 0 {
			return fmt.Errorf("none of the %d messages has a position", len(o.stream))
		}
	}
	return nil
}

func intExpect(get func(string) (any, bool), k string) (int, bool) {
	v, ok := get(k)
	if !ok {
		return 0, false
	}
	n, ok := number(v)
	return int(n), ok
}

func number(v any) (float64, bool) {
	switch t := v.(type) {
	case json.Number:
		f, err := t.Float64()
		return f, err == nil
	case float64:
		return t, true
	case int:
		return float64(t), true
	}
	return 0, false
}

// matchFields compares top-level fields (proto names) with JSON values.
func matchFields(m proto.Message, want map[string]any) error {
	keys := make([]string, 0, len(want))
	for k := range want {
		keys = append(keys, k)
	}
	sort.Strings(keys)
	rm := m.ProtoReflect()
	for _, k := range keys {
		fd := rm.Descriptor().Fields().ByName(protoreflect.Name(k))
		if fd == nil {
			return fmt.Errorf("%s has no field %q", rm.Descriptor().FullName(), k)
		}
		if err := matchValue(fd, rm.Get(fd), want[k]); err != nil {
			return fmt.Errorf("%s: %v", k, err)
		}
	}
	return nil
}

func matchValue(fd protoreflect.FieldDescriptor, got protoreflect.Value, want any) error {
	if fd.IsList() || fd.IsMap() {
		return fmt.Errorf("comparing repeated fields is not supported")
	}
	switch fd.Kind() {
	case protoreflect.StringKind:
		if w, _ := want.(string); got.String() != w || want == nil {
			return fmt.Errorf("%q, want %v", got.String(), jsonText(want))
		}
	case protoreflect.BoolKind:
		if w, ok := want.(bool); !ok || got.Bool() != w {
			return fmt.Errorf("%v, want %v", got.Bool(), jsonText(want))
		}
	case protoreflect.EnumKind:
		num := got.Enum()
		ev := fd.Enum().Values().ByNumber(num)
		switch w := want.(type) {
		case string:
			if ev == nil || string(ev.Name()) != w {
				return fmt.Errorf("%v, want %s", enumName(ev, num), w)
			}
		default:
			n, ok := number(want)
			if !ok || float64(num) != n {
				return fmt.Errorf("%v, want %v", enumName(ev, num), jsonText(want))
			}
		}
	case protoreflect.MessageKind, protoreflect.GroupKind, protoreflect.BytesKind:
		return fmt.Errorf("comparing %v fields is not supported", fd.Kind())
	default:
		w, ok := number(want)
		if !ok {
			return fmt.Errorf("want %v, not a number", jsonText(want))
		}
		var g float64
		switch fd.Kind() {
		case protoreflect.FloatKind, protoreflect.DoubleKind:
			g = got.Float()
		case protoreflect.Uint32Kind, protoreflect.Uint64Kind, protoreflect.Fixed32Kind, protoreflect.Fixed64Kind:
			g = float64(got.Uint())
		default:
			g = float64(got.Int())
		}
		if g != w {
			return fmt.Errorf("%v, want %v", g, w)
		}
	}
	return nil
}

func enumName(ev protoreflect.EnumValueDescriptor, n protoreflect.EnumNumber) string {
	if ev == nil {
		return fmt.Sprint(int32(n))
	}
	return string(ev.Name())
}

func numericField(m proto.Message, name string) (float64, bool) {
	rm := m.ProtoReflect()
	fd := rm.Descriptor().Fields().ByName(protoreflect.Name(name))
	if fd == nil || fd.IsList() {
		return 0, false
	}
	v := rm.Get(fd)
	switch fd.Kind() {
	case protoreflect.FloatKind, protoreflect.DoubleKind:
		return v.Float(), true
	case protoreflect.Uint32Kind, protoreflect.Uint64Kind, protoreflect.Fixed32Kind, protoreflect.Fixed64Kind:
		return float64(v.Uint()), true
	case protoreflect.Int32Kind, protoreflect.Int64Kind, protoreflect.Sint32Kind, protoreflect.Sint64Kind,
		protoreflect.Sfixed32Kind, protoreflect.Sfixed64Kind:
		return float64(v.Int()), true
	}
	return 0, false
}

func jsonText(v any) string {
	b, err := json.Marshal(v)
	if err != nil {
		return fmt.Sprint(v)
	}
	return string(b)
}
