//! One joint as the paper builds it: a brushless motor behind a three-stage planetary gearbox,
//! with reflected inertia, viscous and Coulomb friction, a torque limit, a torque-speed curve
//! (120 deg/s unloaded falling to 30 deg/s at full load) and a slip clutch.

/// Parameters of one joint (SI units, at the gearbox output).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointParams {
    /// Rotor inertia times the gear ratio squared, plus the link's own inertia about the axis.
    pub inertia_kgm2: f64,
    /// Viscous friction, N m s / rad.
    pub viscous_nms: f64,
    /// Coulomb (dry) friction, N m.
    pub coulomb_nm: f64,
    /// Continuous torque limit (the URDF effort).
    pub torque_limit_nm: f64,
    /// The slip clutch lets the output turn when the load exceeds this.
    pub clutch_slip_nm: f64,
    /// No-load speed, rad/s.
    pub speed_unloaded: f64,
    /// Speed at the full torque limit, rad/s.
    pub speed_full_load: f64,
    pub lower: f64,
    pub upper: f64,
}

impl JointParams {
    /// Parameters for a joint of the given effort and no-load speed, scaled from the paper's arm:
    /// a 3-stage planetary (ratio ~100) on an outrunner gives a reflected inertia of roughly
    /// `0.005 * effort` kg m^2; friction is 3% of the effort (Coulomb) and `0.01 * effort` N m s.
    pub fn from_limits(effort: f64, speed_unloaded: f64, lower: f64, upper: f64) -> Self {
        Self {
            inertia_kgm2: (0.005 * effort).max(2e-3),
            viscous_nms: 0.01 * effort,
            coulomb_nm: 0.03 * effort,
            torque_limit_nm: effort,
            clutch_slip_nm: 1.25 * effort,
            speed_unloaded,
            speed_full_load: speed_unloaded * homearm_urdf::FULL_LOAD_SPEED_SHARE,
            lower,
            upper,
        }
    }

    /// The motor torque available at speed `v` in the direction of `v` (the torque-speed line
    /// through (full-load speed, torque limit) and (no-load speed, 0)); braking is not limited.
    pub fn torque_available(&self, v: f64, towards: f64) -> f64 {
        if towards * v <= 0.0 {
            return self.torque_limit_nm;
        }
        let s = v.abs();
        let span = (self.speed_unloaded - self.speed_full_load).max(1e-9);
        let frac = ((self.speed_unloaded - s) / span).clamp(0.0, 1.0);
        self.torque_limit_nm * frac.min(1.0)
    }
}

/// The state of one joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointState {
    pub q: f64,
    pub qd: f64,
    /// The torque the gearbox output applied in the last substep.
    pub tau: f64,
    /// Whether the clutch slipped in the last substep.
    pub slipping: bool,
}

/// Below this speed the joint is taken to be at rest (Coulomb stiction).
const REST_SPEED: f64 = 1e-4;

/// Advances one joint by `dt` under motor torque command `tau_cmd` and external (gravity) load
/// torque `tau_load` (the torque the load applies, e.g. `-gravity_holding_torque`). Never leaves
/// the joint's limits: a limit is a hard stop.
pub fn step(p: &JointParams, s: &mut JointState, tau_cmd: f64, tau_load: f64, dt: f64) {
    let avail = p.torque_available(s.qd, tau_cmd);
    let mut tau_motor = tau_cmd.clamp(-avail, avail);
    // The clutch between gearbox and link transmits at most its slip torque: a load above it
    // cannot be held, whatever the motor does, and the link gives way against the slip torque.
    s.slipping = tau_load.abs() > p.clutch_slip_nm;
    if s.slipping {
        tau_motor = -tau_load.signum() * p.clutch_slip_nm;
    }
    let drive = tau_motor + tau_load - p.viscous_nms * s.qd;
    let net = if s.qd.abs() < REST_SPEED {
        // Stiction: dry friction cancels up to its limit.
        if drive.abs() <= p.coulomb_nm {
            0.0
        } else {
            drive - p.coulomb_nm * drive.signum()
        }
    } else {
        drive - p.coulomb_nm * s.qd.signum()
    };
    let qd_new = s.qd + net / p.inertia_kgm2 * dt;
    // Dry friction cannot reverse the motion within a step.
    let qd_new = if s.qd.abs() >= REST_SPEED && qd_new * s.qd < 0.0 && drive.abs() <= p.coulomb_nm {
        0.0
    } else {
        qd_new
    };
    s.qd = qd_new;
    s.q += s.qd * dt;
    if s.q <= p.lower {
        s.q = p.lower;
        s.qd = s.qd.max(0.0);
    } else if s.q >= p.upper {
        s.q = p.upper;
        s.qd = s.qd.min(0.0);
    }
    s.tau = tau_motor;
}
