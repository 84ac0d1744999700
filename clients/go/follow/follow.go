// Package follow is the control law of an AGV that follows its operator: a
// pure function from the latest target estimate (robot frame R: x forward,
// y left, metres) to a velocity command (linear v [m/s], angular w [rad/s]).
//
// It keeps a following distance, turns toward the target, slows down as the
// position covariance grows (through the 95 % ellipse's semi-major axis) and
// decays to a stop when the tracker is not following (LOST, NO_TARGET,
// SEARCHING, COASTING, no fresh pose). Accelerations are limited, so every
// change, stops included, is a ramp.
package follow

import (
	"math"

	"tether.dev/tether/clients/go/tetherpb"
)

// Params of the control law. Zero (or negative) fields take the
// DefaultParams value (Normalize); NoReverse forbids backing up.
type Params struct {
	Distance    float64 // following distance [m] (1.2)
	Deadband    float64 // |range - Distance| below which v is 0 [m] (0.05)
	KLinear     float64 // v per metre of distance error [1/s] (0.8)
	KAngular    float64 // w per radian of bearing [1/s] (1.8)
	MaxLinear   float64 // forward speed limit [m/s] (1.0)
	MaxReverse  float64 // backing-up speed limit [m/s] (0.3)
	NoReverse   bool    // never back up (MaxReverse treated as 0)
	MaxAngular  float64 // turn rate limit [rad/s] (1.5)
	MaxLinAccel float64 // |dv/dt| limit [m/s²] (1.0)
	MaxAngAccel float64 // |dw/dt| limit [rad/s²] (3.0)
	// Covariance slowdown on the 95 % ellipse's semi-major axis a [m]: full
	// speed up to ConfidentAxis, none from StopAxis on, linear in between.
	ConfidentAxis float64 // (0.3)
	StopAxis      float64 // (1.0)
	// ReacquiringScale scales the speed while the identity is re-confirmed
	// (TARGET_STATE_REACQUIRING) (0.5).
	ReacquiringScale float64
	// MaxDt caps the time step [s] used by the acceleration limits, so a
	// long pause does not allow a jump (0.2).
	MaxDt float64
}

// DefaultParams: 1.2 m behind, at most 1 m/s forward.
var DefaultParams = Params{
	Distance: 1.2, Deadband: 0.05, KLinear: 0.8, KAngular: 1.8,
	MaxLinear: 1.0, MaxReverse: 0.3, MaxAngular: 1.5,
	MaxLinAccel: 1.0, MaxAngAccel: 3.0,
	ConfidentAxis: 0.3, StopAxis: 1.0, ReacquiringScale: 0.5, MaxDt: 0.2,
}

// Normalize fills zero (or negative) fields from DefaultParams.
func (p Params) Normalize() Params {
	d := DefaultParams
	fill := func(v *float64, def float64) {
		if !(*v > 0) {
			*v = def
		}
	}
	fill(&p.Distance, d.Distance)
	fill(&p.Deadband, d.Deadband)
	fill(&p.KLinear, d.KLinear)
	fill(&p.KAngular, d.KAngular)
	fill(&p.MaxLinear, d.MaxLinear)
	fill(&p.MaxReverse, d.MaxReverse)
	if p.NoReverse {
		p.MaxReverse = 0
	}
	fill(&p.MaxAngular, d.MaxAngular)
	fill(&p.MaxLinAccel, d.MaxLinAccel)
	fill(&p.MaxAngAccel, d.MaxAngAccel)
	fill(&p.ConfidentAxis, d.ConfidentAxis)
	fill(&p.StopAxis, d.StopAxis)
	if p.StopAxis <= p.ConfidentAxis {
		p.StopAxis = p.ConfidentAxis + 1e-6
	}
	fill(&p.ReacquiringScale, d.ReacquiringScale)
	p.ReacquiringScale = math.Min(p.ReacquiringScale, 1)
	fill(&p.MaxDt, d.MaxDt)
	return p
}

// Target is what the control law needs from a TargetPose.
type Target struct {
	X, Y          float64 // position in R [m]
	Cxx, Cxy, Cyy float64 // position covariance [m²]
	State         tetherpb.TargetState
	// Valid is false when there is no usable pose (none yet, or too old):
	// the command decays to a stop whatever the other fields say.
	Valid bool
}

// FromPose takes the Target out of a TargetPose (nil: not Valid).
func FromPose(p *tetherpb.TargetPose) Target {
	if p == nil {
		return Target{}
	}
	t := Target{State: p.State, Valid: true}
	if p.PositionM != nil {
		t.X, t.Y = p.PositionM.X, p.PositionM.Y
	}
	if c := p.PositionCovarianceM2; c != nil {
		t.Cxx, t.Cxy, t.Cyy = c.Xx, c.Xy, c.Yy
	}
	return t
}

// Command is a velocity command and why it is what it is.
type Command struct {
	V, W   float64 // linear [m/s] (+ forward) and angular [rad/s] (+ left) velocity
	Scale  float64 // the speed scale applied: covariance x state, in [0, 1]
	Reason string  // "follow", "hold" (in the deadband), "uncertain", "stop: <state>"
}

// Following reports whether the tracker's state is one to drive on.
func Following(s tetherpb.TargetState) bool {
	switch s {
	case tetherpb.TargetState_TARGET_STATE_TRACKING, tetherpb.TargetState_TARGET_STATE_UWB_ONLY,
		tetherpb.TargetState_TARGET_STATE_CAMERA_ONLY, tetherpb.TargetState_TARGET_STATE_REACQUIRING:
		return true
	}
	return false
}

// SemiMajor95 is the semi-major axis [m] of the 95 % ellipse of the
// covariance [[xx, xy], [xy, yy]]: sqrt(5.991 λmax). A non-finite or
// negative covariance gives +Inf.
func SemiMajor95(xx, xy, yy float64) float64 {
	tr := xx + yy
	disc := math.Sqrt((xx-yy)*(xx-yy)/4 + xy*xy)
	lmax := tr/2 + disc
	if math.IsNaN(lmax) || xx < 0 || yy < 0 {
		return math.Inf(1)
	}
	return math.Sqrt(5.991 * lmax)
}

// CovarianceScale is the speed factor for a semi-major axis a: 1 up to
// ConfidentAxis, 0 from StopAxis on, linear in between.
func (p Params) CovarianceScale(a float64) float64 {
	p = p.Normalize()
	switch {
	case a <= p.ConfidentAxis:
		return 1
	case a >= p.StopAxis || math.IsNaN(a):
		return 0
	}
	return (p.StopAxis - a) / (p.StopAxis - p.ConfidentAxis)
}

// Desired is the command the law wants now, before the acceleration limits.
func Desired(p Params, t Target) Command {
	p = p.Normalize()
	finite := !math.IsNaN(t.X+t.Y+t.Cxx+t.Cxy+t.Cyy) && !math.IsInf(t.X+t.Y+t.Cxx+t.Cxy+t.Cyy, 0)
	switch {
	case !t.Valid:
		return Command{Reason: "stop: no pose"}
	case !Following(t.State):
		return Command{Reason: "stop: " + stateName(t.State)}
	case !finite:
		return Command{Reason: "stop: non-finite pose"}
	}
	scale := p.CovarianceScale(SemiMajor95(t.Cxx, t.Cxy, t.Cyy))
	if t.State == tetherpb.TargetState_TARGET_STATE_REACQUIRING {
		scale *= p.ReacquiringScale
	}
	if scale <= 0 {
		return Command{Reason: "uncertain"}
	}

	rng := math.Hypot(t.X, t.Y)
	bearing := math.Atan2(t.Y, t.X)
	reason := "follow"

	e := rng - p.Distance
	if math.Abs(e) <= p.Deadband {
		e, reason = 0, "hold"
	} else if e > 0 {
		e -= p.Deadband
	} else {
		e += p.Deadband
	}
	v := p.KLinear * e
	// Drive only toward where the target is: full speed straight ahead,
	// none when it is beside or behind (turn first).
	if c := math.Cos(bearing); c > 0 {
		v *= c
	} else {
		v = 0
	}
	w := p.KAngular * bearing
	v = clamp(v, -p.MaxReverse, p.MaxLinear) * scale
	w = clamp(w, -p.MaxAngular, p.MaxAngular) * scale
	if scale < 1 && reason == "follow" {
		reason = "uncertain"
	}
	return Command{V: v, W: w, Scale: scale, Reason: reason}
}

// Step is the control law: the command after prev, dt seconds later, for
// target t. It moves from prev toward Desired at most MaxLinAccel·dt and
// MaxAngAccel·dt, so a stop is a ramp down, not a jump.
func Step(p Params, prev Command, t Target, dt float64) Command {
	p = p.Normalize()
	if !(dt > 0) {
		dt = 0
	}
	if dt > p.MaxDt {
		dt = p.MaxDt
	}
	want := Desired(p, t)
	if math.IsNaN(prev.V) || math.IsNaN(prev.W) {
		prev = Command{}
	}
	want.V = prev.V + clamp(want.V-prev.V, -p.MaxLinAccel*dt, p.MaxLinAccel*dt)
	want.W = prev.W + clamp(want.W-prev.W, -p.MaxAngAccel*dt, p.MaxAngAccel*dt)
	// Snap tiny residues to an exact stop.
	if math.Abs(want.V) < 1e-9 {
		want.V = 0
	}
	if math.Abs(want.W) < 1e-9 {
		want.W = 0
	}
	return want
}

func clamp(x, lo, hi float64) float64 { return math.Max(lo, math.Min(hi, x)) }

func stateName(s tetherpb.TargetState) string {
	const prefix = "TARGET_STATE_"
	n := s.String()
	if len(n) > len(prefix) && n[:len(prefix)] == prefix {
		return n[len(prefix):]
	}
	return n
}
