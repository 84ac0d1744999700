package follow

import (
	"math"
	"testing"

	"tether.dev/tether/clients/go/tetherpb"
)

const tracking = tetherpb.TargetState_TARGET_STATE_TRACKING

// sharp is a target with a small covariance (95 % semi-major ~0.1 m).
func sharp(x, y float64) Target {
	return Target{X: x, Y: y, Cxx: 0.002, Cyy: 0.001, State: tracking, Valid: true}
}

// settle runs Step until the acceleration limits no longer matter.
func settle(p Params, t Target) Command {
	var c Command
	for i := 0; i < 200; i++ {
		c = Step(p, c, t, 0.05)
	}
	return c
}

func near(t *testing.T, what string, got, want, tol float64) {
	t.Helper()
	if math.Abs(got-want) > tol {
		t.Errorf("%s = %.4f, want %.4f ± %.4f", what, got, want, tol)
	}
}

func TestDistanceKeeping(t *testing.T) {
	p := DefaultParams
	// At the following distance, straight ahead: hold still.
	c := settle(p, sharp(p.Distance, 0))
	near(t, "v at the distance", c.V, 0, 1e-9)
	near(t, "w straight ahead", c.W, 0, 1e-9)
	if c.Reason != "hold" {
		t.Errorf("reason = %q, want hold", c.Reason)
	}
	// Inside the deadband: still hold.
	c = settle(p, sharp(p.Distance+p.Deadband*0.9, 0))
	near(t, "v in the deadband", c.V, 0, 1e-9)
	// Farther: forward, proportional to the error beyond the deadband.
	c = settle(p, sharp(p.Distance+0.5, 0))
	near(t, "v 0.5 m too far", c.V, p.KLinear*(0.5-p.Deadband), 1e-6)
	// Closer: back up.
	c = settle(p, sharp(p.Distance-0.3, 0))
	if c.V >= 0 {
		t.Errorf("v 0.3 m too close = %.3f, want < 0", c.V)
	}
	// ... unless reversing is off.
	q := p
	q.NoReverse = true
	c = settle(q, sharp(p.Distance-0.3, 0))
	near(t, "v too close with NoReverse", c.V, 0, 1e-9)
	// A custom distance.
	q = p
	q.Distance = 2.0
	near(t, "v at 2 m with Distance 2", settle(q, sharp(2.0, 0)).V, 0, 1e-9)
	if settle(q, sharp(1.5, 0)).V >= 0 {
		t.Error("with Distance 2, a target at 1.5 m should make the robot back up")
	}
}

func TestTurnsTowardTheTarget(t *testing.T) {
	p := DefaultParams
	left := settle(p, sharp(2, 0.5))
	right := settle(p, sharp(2, -0.5))
	if !(left.W > 0 && right.W < 0) {
		t.Errorf("w left %.3f (want > 0), right %.3f (want < 0)", left.W, right.W)
	}
	near(t, "w symmetric", left.W, -right.W, 1e-9)
	near(t, "w proportional to bearing", left.W, p.KAngular*math.Atan2(0.5, 2), 1e-6)
	// A target beside the robot: turn on the spot, no forward motion.
	side := settle(p, sharp(0, 3))
	near(t, "v with the target beside", side.V, 0, 1e-9)
	if side.W <= 0 {
		t.Errorf("w with the target on the left = %.3f, want > 0", side.W)
	}
	// Behind: turn, do not drive.
	behind := settle(p, sharp(-3, 0.1))
	near(t, "v with the target behind", behind.V, 0, 1e-9)
}

func TestSaturation(t *testing.T) {
	p := DefaultParams
	far := settle(p, sharp(50, 0))
	near(t, "v far away", far.V, p.MaxLinear, 1e-9)
	turn := settle(p, sharp(0.1, 5))
	near(t, "w hard left", turn.W, p.MaxAngular, 1e-9)
	turn = settle(p, sharp(0.1, -5))
	near(t, "w hard right", turn.W, -p.MaxAngular, 1e-9)
	close := settle(p, sharp(0.05, 0))
	near(t, "v very close", close.V, -p.MaxReverse, 1e-9)

	// Acceleration limits: from rest, one step of dt moves v by at most MaxLinAccel*dt.
	c := Step(p, Command{}, sharp(50, 0), 0.1)
	near(t, "v after one 0.1 s step", c.V, p.MaxLinAccel*0.1, 1e-9)
	c = Step(p, Command{}, sharp(0.1, 5), 0.1)
	near(t, "w after one 0.1 s step", c.W, p.MaxAngAccel*0.1, 1e-9)
	// A long pause is capped by MaxDt.
	c = Step(p, Command{}, sharp(50, 0), 10)
	near(t, "v after a 10 s gap", c.V, p.MaxLinAccel*p.MaxDt, 1e-9)
	// dt <= 0 changes nothing.
	prev := Command{V: 0.4, W: 0.1}
	c = Step(p, prev, sharp(50, 0), 0)
	near(t, "v with dt 0", c.V, 0.4, 1e-12)
}

func TestSemiMajor95(t *testing.T) {
	near(t, "isotropic", SemiMajor95(0.04, 0, 0.04), math.Sqrt(5.991*0.04), 1e-12)
	near(t, "axis-aligned", SemiMajor95(0.01, 0, 0.09), math.Sqrt(5.991*0.09), 1e-12)
	// [[2,1],[1,2]] has eigenvalues 3 and 1.
	near(t, "rotated", SemiMajor95(2, 1, 2), math.Sqrt(5.991*3), 1e-12)
	if !math.IsInf(SemiMajor95(math.NaN(), 0, 1), 1) || !math.IsInf(SemiMajor95(-1, 0, 1), 1) {
		t.Error("a bad covariance should give +Inf")
	}
}

func TestCovarianceSlowdown(t *testing.T) {
	p := DefaultParams
	// Covariance giving a semi-major axis of a: isotropic a²/5.991.
	fuzzy := func(a float64) Target {
		t := sharp(3, 0.4)
		t.Cxx, t.Cxy, t.Cyy = a*a/5.991, 0, a*a/5.991
		return t
	}
	near(t, "scale at ConfidentAxis", p.CovarianceScale(p.ConfidentAxis), 1, 1e-12)
	near(t, "scale halfway", p.CovarianceScale((p.ConfidentAxis+p.StopAxis)/2), 0.5, 1e-12)
	near(t, "scale at StopAxis", p.CovarianceScale(p.StopAxis), 0, 1e-12)

	full := settle(p, fuzzy(0.1))
	prevV, prevW := full.V, full.W
	for _, a := range []float64{0.4, 0.55, 0.7, 0.85, 0.99} {
		c := settle(p, fuzzy(a))
		if !(c.V < prevV && math.Abs(c.W) < math.Abs(prevW)) {
			t.Errorf("a = %.2f: v %.3f, w %.3f; want both below the previous %.3f, %.3f",
				a, c.V, c.W, prevV, prevW)
		}
		if c.Reason != "uncertain" {
			t.Errorf("a = %.2f: reason %q, want uncertain", a, c.Reason)
		}
		near(t, "v scaled", c.V, full.V*p.CovarianceScale(a), 1e-6)
		prevV, prevW = c.V, c.W
	}
	stop := settle(p, fuzzy(1.5))
	near(t, "v with a huge covariance", stop.V, 0, 1e-9)
	near(t, "w with a huge covariance", stop.W, 0, 1e-9)
}

func TestStopsWhenNotFollowing(t *testing.T) {
	p := DefaultParams
	moving := settle(p, sharp(4, 1))
	if moving.V <= 0.5 || moving.W <= 0 {
		t.Fatalf("setup: not moving (%+v)", moving)
	}
	stops := []tetherpb.TargetState{
		tetherpb.TargetState_TARGET_STATE_LOST, tetherpb.TargetState_TARGET_STATE_NO_TARGET,
		tetherpb.TargetState_TARGET_STATE_SEARCHING, tetherpb.TargetState_TARGET_STATE_COASTING,
		tetherpb.TargetState_TARGET_STATE_UNSPECIFIED,
	}
	for _, s := range stops {
		tgt := sharp(4, 1)
		tgt.State = s
		if Following(s) {
			t.Errorf("%v counts as following", s)
		}
		// Decays: never up, never a jump larger than the limits, reaches 0.
		c, dt := moving, 0.05
		steps := 0
		for c.V != 0 || c.W != 0 {
			next := Step(p, c, tgt, dt)
			if next.V > c.V || math.Abs(next.W) > math.Abs(c.W) {
				t.Fatalf("%v: command grew from %+v to %+v", s, c, next)
			}
			if c.V-next.V > p.MaxLinAccel*dt+1e-12 || math.Abs(c.W-next.W) > p.MaxAngAccel*dt+1e-12 {
				t.Fatalf("%v: jump from %+v to %+v", s, c, next)
			}
			c = next
			if steps++; steps > 1000 {
				t.Fatalf("%v: never stopped (%+v)", s, c)
			}
		}
		if steps < 2 {
			t.Errorf("%v: stopped in %d step(s), want a ramp", s, steps)
		}
		if want := "stop: " + stateName(s); c.Reason != want {
			t.Errorf("reason %q, want %q", c.Reason, want)
		}
	}
	// No pose at all (or a stale one): also a stop.
	if c := settle(p, Target{X: 3, State: tracking}); c.V != 0 || c.W != 0 || c.Reason != "stop: no pose" {
		t.Errorf("invalid target: %+v", c)
	}
	// Non-finite numbers: stop.
	bad := sharp(3, 0)
	bad.Cxx = math.NaN()
	if c := settle(p, bad); c.V != 0 || c.W != 0 {
		t.Errorf("NaN covariance: %+v", c)
	}
	// The following states drive; REACQUIRING at ReacquiringScale.
	ahead := settle(p, sharp(4, 0)).V
	for _, s := range []tetherpb.TargetState{tetherpb.TargetState_TARGET_STATE_UWB_ONLY,
		tetherpb.TargetState_TARGET_STATE_CAMERA_ONLY} {
		tgt := sharp(4, 0)
		tgt.State = s
		near(t, s.String()+" v", settle(p, tgt).V, ahead, 1e-9)
	}
	re := sharp(4, 0)
	re.State = tetherpb.TargetState_TARGET_STATE_REACQUIRING
	near(t, "REACQUIRING v", settle(p, re).V, ahead*p.ReacquiringScale, 1e-9)
}

func TestFromPoseAndNormalize(t *testing.T) {
	pose := &tetherpb.TargetPose{
		PositionM:            &tetherpb.Point2{X: 2, Y: -1},
		PositionCovarianceM2: &tetherpb.Covariance2{Xx: 0.1, Xy: 0.01, Yy: 0.2},
		State:                tetherpb.TargetState_TARGET_STATE_UWB_ONLY,
	}
	got := FromPose(pose)
	want := Target{X: 2, Y: -1, Cxx: 0.1, Cxy: 0.01, Cyy: 0.2, State: pose.State, Valid: true}
	if got != want {
		t.Errorf("FromPose = %+v, want %+v", got, want)
	}
	if FromPose(nil).Valid {
		t.Error("FromPose(nil) is valid")
	}
	if n := (Params{}).Normalize(); n != DefaultParams.Normalize() {
		t.Errorf("zero Params normalise to %+v, want the defaults", n)
	}
	n := Params{Distance: 2, NoReverse: true}.Normalize()
	if n.Distance != 2 || n.MaxReverse != 0 || n.MaxLinear != DefaultParams.MaxLinear {
		t.Errorf("Normalize kept the wrong fields: %+v", n)
	}
}
