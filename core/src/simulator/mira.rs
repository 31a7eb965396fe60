//! The MIRA simulator: a seeded, physically plausible stand-in for the paper's MIRA robot
//! (DESIGN.md section 6), so that `dfr demo` and the tests run the whole study without a
//! download.
//!
//! The robot is a differential-drive base with a sonar in front, a pan/tilt camera head, and a
//! gripper on a vertical lift, standing in front of a table. Each recording is one of the 14
//! [`ACTIONS`], played as a short script of phases (accelerate–cruise–brake, lower–close–raise,
//! …) through simple kinematics, and read by 12 sensors every 0.1 s (see [`sensors`]). Every
//! recording varies speeds, distances, timing, idle lead-in/out and starting poses; the
//! continuous sensors carry Gaussian noise and the discrete ones rare one-reading glitches, so
//! that similar actions overlap and a recording's readings are not a lookup of its label.
//!
//! Recordings come out rep-major (for rep in 0..reps, for action in [`ACTIONS`] order), one at a
//! time. Recording (rep, action) draws from its own ChaCha8 stream of the seed, so it is the
//! same whatever `reps` is. `docs/mira.md` documents every sensor and action.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::error::SourceError;
use crate::panel::{RecordedObject, SensorMeta, Series};
use crate::sources::PanelSource;

/// The 14 actions, in the order the simulator plays them within a repetition; each is also the
/// recording's label.
pub const ACTIONS: [&str; 14] = [
    "turn_left",
    "turn_right",
    "forward",
    "backward",
    "head_up",
    "move",
    "head_down",
    "head_right",
    "head_left",
    "pick",
    "put",
    "lift",
    "drop",
    "touch",
];

/// Seconds between two readings (the sensors are read at 10 Hz).
pub const READING_INTERVAL_S: f64 = 0.1;

/// The 12 sensors, in column order: nine continuous ones, then three discrete ones with their
/// states in a meaningful order (rest state first).
pub fn sensors() -> Vec<SensorMeta> {
    vec![
        SensorMeta::continuous("wheel_left_mps"),
        SensorMeta::continuous("wheel_right_mps"),
        SensorMeta::continuous("gyro_yaw_dps"),
        SensorMeta::continuous("sonar_m"),
        SensorMeta::continuous("head_pan_deg"),
        SensorMeta::continuous("head_tilt_deg"),
        SensorMeta::continuous("lift_m"),
        SensorMeta::continuous("grip_mm"),
        SensorMeta::continuous("motor_current_a"),
        SensorMeta::discrete("gripper", ["open", "closed"]),
        SensorMeta::discrete("ir_beam", ["clear", "blocked"]),
        SensorMeta::discrete("touch", ["none", "contact"]),
    ]
}

/// Number of continuous sensors (the first columns of [`sensors`]).
const CONTINUOUS: usize = 9;

/// What to simulate: the seed of every random draw and the number of recordings per action.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MiraConfig {
    /// Seed of the whole dataset; recording (rep, action) uses its own stream of it.
    pub seed: u64,
    /// Recordings per action (the paper's 20 by default); at least 1.
    pub reps: usize,
}

impl Default for MiraConfig {
    /// The paper's setting: 20 recordings of each action, seed 0.
    fn default() -> Self {
        MiraConfig { seed: 0, reps: 20 }
    }
}

/// A [`PanelSource`] that generates the MIRA recordings one at a time, rep-major.
#[derive(Debug, Clone)]
pub struct MiraSimulator {
    config: MiraConfig,
    sensors: Vec<SensorMeta>,
    total: usize,
    next: usize,
    normal: Normal<f64>,
}

impl MiraSimulator {
    /// A simulator of `config.reps` recordings of each action; `reps = 0` is an error.
    pub fn new(config: MiraConfig) -> Result<MiraSimulator, SourceError> {
        if config.reps == 0 {
            return Err(SourceError::Parameter(
                "mira simulator: reps must be at least 1, got 0".to_string(),
            ));
        }
        let total = config.reps.checked_mul(ACTIONS.len()).ok_or_else(|| {
            SourceError::Parameter(format!("mira simulator: reps {} is too large", config.reps))
        })?;
        let normal = Normal::new(0.0, 1.0).map_err(|e| {
            SourceError::Parameter(format!("mira simulator: noise distribution: {e}"))
        })?;
        Ok(MiraSimulator { config, sensors: sensors(), total, next: 0, normal })
    }

    /// The configuration this simulator was made with.
    pub fn config(&self) -> MiraConfig {
        self.config
    }

    /// Recording `rep` of action `action` (an index into [`ACTIONS`]), independent of where the
    /// stream is; it is the object the stream yields at position `rep * 14 + action`.
    pub fn recording(&self, rep: usize, action: usize) -> Result<RecordedObject, SourceError> {
        if rep >= self.config.reps || action >= ACTIONS.len() {
            return Err(SourceError::Parameter(format!(
                "mira simulator: no recording (rep {rep}, action {action}); \
                 reps is {} and there are {} actions",
                self.config.reps,
                ACTIONS.len()
            )));
        }
        Ok(generate(self.config.seed, rep, action, self.normal))
    }
}

impl PanelSource for MiraSimulator {
    fn sensors(&self) -> &[SensorMeta] {
        &self.sensors
    }

    fn object_count(&self) -> Option<usize> {
        Some(self.total)
    }

    fn next_object(&mut self) -> Result<Option<RecordedObject>, SourceError> {
        if self.next >= self.total {
            return Ok(None);
        }
        let index = self.next;
        self.next += 1;
        let (rep, action) = (index / ACTIONS.len(), index % ACTIONS.len());
        Ok(Some(generate(self.config.seed, rep, action, self.normal)))
    }

    fn origin(&self) -> String {
        format!("mira simulator seed={} reps={}", self.config.seed, self.config.reps)
    }
}

// ---------------------------------------------------------------------------------------------
// Geometry and hardware constants. Lengths in metres, angles in degrees unless named `_rad`.

/// Distance between the two drive wheels.
const WHEELBASE_M: f64 = 0.30;
/// How far ahead of the wheel axle the sonar sits.
const SONAR_OFFSET_M: f64 = 0.12;
/// The sonar's range: no echo reads as the maximum.
const SONAR_MAX_M: f64 = 3.0;
/// The sonar's blind zone.
const SONAR_MIN_M: f64 = 0.03;
/// Ray directions sampling the sonar's cone (±12° around the heading).
const SONAR_RAYS_DEG: [f64; 5] = [-12.0, -6.0, 0.0, 6.0, 12.0];
/// How far the fingertips reach ahead of the sonar.
const REACH_M: f64 = 0.18;
/// Closest the robot's body (the sonar) gets to the table edge.
const BODY_CLEARANCE_M: f64 = 0.02;
/// The lift's upper limit (its lower limit is 0, or the table top when over the table).
const LIFT_MAX_M: f64 = 0.35;
/// The floor in lift coordinates (the lift's lower limit is 2 cm above it).
const FLOOR_M: f64 = -0.02;
/// Height of the IR beam between the fingers above the fingertips.
const BEAM_OFFSET_M: f64 = 0.012;
/// Finger opening of the open gripper.
const GRIP_OPEN_MM: f64 = 80.0;
/// Head pan limits (positive: left).
const PAN_LIMIT_DEG: f64 = 90.0;
/// Head tilt limits (positive: up).
const TILT_MIN_DEG: f64 = -40.0;
/// Head tilt upper limit.
const TILT_MAX_DEG: f64 = 30.0;
/// Safety cap on a recording's length (scripts finish well before).
const MAX_READINGS: usize = 110;

/// Everything about a recording's surroundings and hardware that stays fixed while it runs.
#[derive(Debug, Clone)]
struct World {
    /// x of the table's front edge (the robot starts at the origin facing +x).
    table_x: f64,
    /// The table's extent across, `(right, left)` in y.
    table_y: (f64, f64),
    /// The table top, in lift coordinates.
    table_top: f64,
    /// The wall behind the table, the wall behind the robot, and the side walls.
    back_wall_x: f64,
    rear_wall_x: f64,
    left_wall_y: f64,
    right_wall_y: f64,
    /// The object's height and width (the gripper stalls on it at this opening).
    object_height: f64,
    object_width_mm: f64,
    /// Actual over commanded wheel speed, per wheel (calibration mismatch).
    gain_left: f64,
    gain_right: f64,
    /// Acceleration limits of the wheels (m/s²), the lift (m/s²) and the head (°/s²).
    wheel_accel: f64,
    lift_accel: f64,
    head_accel: f64,
    /// Finger speed in mm per reading.
    grip_step_mm: f64,
    /// The gyro's constant bias in °/s.
    gyro_bias: f64,
}

impl World {
    fn in_table_span(&self, y: f64) -> bool {
        y >= self.table_y.0 && y <= self.table_y.1
    }
}

/// Where the object is relative to the gripper.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Payload {
    /// No object near the fingers.
    None,
    /// An object standing under the gripper with its top at this lift height.
    Below { top: f64 },
    /// Held between the fingers.
    Held,
}

/// The robot's state at one instant.
#[derive(Debug, Clone)]
struct Robot {
    x: f64,
    y: f64,
    heading_rad: f64,
    /// Actual wheel speeds (m/s) and the yaw rate they make (rad/s).
    vl: f64,
    vr: f64,
    omega: f64,
    /// Sum of both wheels' |acceleration| in the last step (m/s²).
    wheel_accel_now: f64,
    /// The wheels pushed against the table in the last step.
    wheels_stalled: bool,
    lift: f64,
    lift_v: f64,
    /// The lift was driven into its lower limit (the table) in the last step.
    lift_stalled: bool,
    pan: f64,
    pan_v: f64,
    tilt: f64,
    tilt_v: f64,
    opening_mm: f64,
    fingers_moving: bool,
    /// The gripper's command (the controller reports `closed` once the fingers stop).
    grip_close: bool,
    payload: Payload,
}

/// The set points a script gives the controllers; they persist until a phase changes them.
#[derive(Debug, Clone, Copy)]
struct Command {
    left: f64,
    right: f64,
    lift: f64,
    lift_speed: f64,
    pan: f64,
    tilt: f64,
    head_speed: f64,
    close: bool,
}

/// Moves `pos` towards `target` with a trapezoidal velocity profile: accelerate at `accel` up
/// to `vmax`, brake in time to stop on the target. Returns the new position and velocity.
fn servo(pos: f64, vel: f64, target: f64, vmax: f64, accel: f64) -> (f64, f64) {
    let dt = READING_INTERVAL_S;
    let error = target - pos;
    let braking = (2.0 * accel * error.abs()).sqrt();
    let desired = error.signum() * vmax.min(braking).min(error.abs() / dt);
    let vel = vel + (desired - vel).clamp(-accel * dt, accel * dt);
    (pos + vel * dt, vel)
}

impl Robot {
    fn sonar_position(&self) -> (f64, f64) {
        (
            self.x + SONAR_OFFSET_M * self.heading_rad.cos(),
            self.y + SONAR_OFFSET_M * self.heading_rad.sin(),
        )
    }

    fn fingertip(&self) -> (f64, f64) {
        let reach = SONAR_OFFSET_M + REACH_M;
        (self.x + reach * self.heading_rad.cos(), self.y + reach * self.heading_rad.sin())
    }

    /// Whether the fingers are over the table top (so the table is the lift's lower limit).
    fn over_table(&self, w: &World) -> bool {
        let (fx, fy) = self.fingertip();
        fx > w.table_x + 0.005 && w.in_table_span(fy)
    }

    /// The lift's lower limit here.
    fn lift_floor(&self, w: &World) -> f64 {
        if self.over_table(w) { w.table_top } else { 0.0 }
    }

    /// Whether an object is between the fingers, in the IR beam.
    fn object_in_beam(&self) -> bool {
        match self.payload {
            Payload::Held => true,
            Payload::Below { top } => self.lift + BEAM_OFFSET_M < top,
            Payload::None => false,
        }
    }

    /// Whether the fingertips press on something: the table top from above, or the table edge
    /// from the front when the gripper is below the table top.
    fn in_contact(&self, w: &World) -> bool {
        let (fx, fy) = self.fingertip();
        let on_top = self.over_table(w) && self.lift <= w.table_top + 0.002;
        let at_edge = self.lift < w.table_top && w.in_table_span(fy) && fx >= w.table_x - 0.002;
        on_top || at_edge
    }

    /// The true sonar distance: the nearest echo among the cone's rays, from the table's front
    /// edge or a wall, capped at the sonar's range.
    fn sonar_distance(&self, w: &World) -> f64 {
        let (sx, sy) = self.sonar_position();
        let mut best = SONAR_MAX_M;
        for ray in SONAR_RAYS_DEG {
            let a = self.heading_rad + ray.to_radians();
            let (c, s) = (a.cos(), a.sin());
            if c > 1e-6 {
                let t = (w.table_x - sx) / c;
                if t > 0.0 && w.in_table_span(sy + t * s) {
                    best = best.min(t);
                }
                best = best.min((w.back_wall_x - sx) / c);
            } else if c < -1e-6 {
                best = best.min((w.rear_wall_x - sx) / c);
            }
            if s > 1e-6 {
                best = best.min((w.left_wall_y - sy) / s);
            } else if s < -1e-6 {
                best = best.min((w.right_wall_y - sy) / s);
            }
        }
        best.clamp(SONAR_MIN_M, SONAR_MAX_M)
    }

    /// The motors' total current (A): electronics, wheels (speed, acceleration, stall), lift
    /// (motion, load, stall, holding), gripper (motion, squeeze) and head servos.
    fn current(&self) -> f64 {
        let held = self.payload == Payload::Held;
        let mut amps = 0.40;
        amps += 0.9 * (self.vl.abs() + self.vr.abs()) + 0.35 * self.wheel_accel_now;
        if self.wheels_stalled {
            amps += 1.2;
        }
        if self.lift_v.abs() > 1e-3 {
            amps += 0.35 + 3.0 * self.lift_v.abs();
            if held && self.lift_v > 0.0 {
                amps += 0.4;
            }
        }
        if self.lift_stalled {
            amps += 0.6;
        }
        if held {
            amps += 0.12 + 0.15;
        }
        if self.fingers_moving {
            amps += 0.25;
        }
        amps + 0.004 * (self.pan_v.abs() + self.tilt_v.abs())
    }

    /// Advances the robot by one reading interval under `cmd`.
    fn step(&mut self, cmd: &Command, w: &World) {
        let dt = READING_INTERVAL_S;
        // Wheels: accelerate towards the set point, then differential-drive kinematics.
        let (old_l, old_r) = (self.vl, self.vr);
        let dv = w.wheel_accel * dt;
        self.vl += (cmd.left * w.gain_left - self.vl).clamp(-dv, dv);
        self.vr += (cmd.right * w.gain_right - self.vr).clamp(-dv, dv);
        let omega = (self.vr - self.vl) / WHEELBASE_M;
        let v = 0.5 * (self.vl + self.vr);
        let mid = self.heading_rad + 0.5 * omega * dt;
        self.x += v * mid.cos() * dt;
        self.y += v * mid.sin() * dt;
        self.heading_rad += omega * dt;
        self.omega = omega;
        // The table stops the robot: the fingertips when the gripper is below its top, else
        // the body.
        let (fx, fy) = self.fingertip();
        let (sx, sy) = self.sonar_position();
        let mut push = 0.0_f64;
        if self.lift < w.table_top && w.in_table_span(fy) {
            push = push.max(fx - w.table_x);
        }
        if w.in_table_span(sy) {
            push = push.max(sx - (w.table_x - BODY_CLEARANCE_M));
        }
        self.wheels_stalled = push > 0.0;
        if self.wheels_stalled {
            self.x -= push;
            self.vl = 0.0;
            self.vr = 0.0;
            self.omega = 0.0;
        }
        self.wheel_accel_now = ((self.vl - old_l).abs() + (self.vr - old_r).abs()) / dt;

        // Lift: bounded speed (slower raising a load), stops on the table or its limits.
        let held = self.payload == Payload::Held;
        let speed =
            if held && cmd.lift > self.lift { 0.85 * cmd.lift_speed } else { cmd.lift_speed };
        let (h, hv) = servo(self.lift, self.lift_v, cmd.lift, speed, w.lift_accel);
        let floor = self.lift_floor(w);
        self.lift_stalled = false;
        if h <= floor {
            self.lift_stalled = cmd.lift < floor - 1e-4;
            self.lift = floor;
            self.lift_v = 0.0;
        } else if h >= LIFT_MAX_M {
            self.lift = LIFT_MAX_M;
            self.lift_v = 0.0;
        } else {
            self.lift = h;
            self.lift_v = hv;
        }

        // Head servos.
        let (p, pv) = servo(self.pan, self.pan_v, cmd.pan, cmd.head_speed, w.head_accel);
        self.pan = p.clamp(-PAN_LIMIT_DEG, PAN_LIMIT_DEG);
        self.pan_v = pv;
        let (t, tv) = servo(self.tilt, self.tilt_v, cmd.tilt, cmd.head_speed, w.head_accel);
        self.tilt = t.clamp(TILT_MIN_DEG, TILT_MAX_DEG);
        self.tilt_v = tv;

        // Gripper: fingers move a few mm per reading and stall on an object between them.
        self.grip_close = cmd.close;
        let before = self.opening_mm;
        self.opening_mm = if cmd.close {
            let stop = if self.object_in_beam() { w.object_width_mm } else { 0.0 };
            (before - w.grip_step_mm).max(stop.min(before))
        } else {
            (before + w.grip_step_mm).min(GRIP_OPEN_MM)
        };
        self.fingers_moving = (self.opening_mm - before).abs() > 0.05;
        match self.payload {
            Payload::Below { .. }
                if cmd.close
                    && self.object_in_beam()
                    && self.opening_mm <= w.object_width_mm + 0.01 =>
            {
                self.payload = Payload::Held;
            }
            Payload::Held if self.opening_mm > w.object_width_mm + 2.0 => {
                // Released: it stays on (or falls to) the table when over it, else the floor.
                let support = if self.over_table(w) { w.table_top } else { FLOOR_M };
                self.payload = Payload::Below { top: support + w.object_height };
            }
            _ => {}
        }
    }
}

/// One step of an action's script.
#[derive(Debug, Clone, Copy)]
enum Phase {
    /// Change nothing for this many readings (idle lead-in/out, dwell).
    Wait(usize),
    /// Set the wheel speeds for this many readings (accelerating, then cruising).
    Drive { left: f64, right: f64, steps: usize },
    /// Spin on the spot at wheel speed `speed` until the heading has turned by `angle_rad`
    /// (signed, positive left), allowing for the braking that follows.
    Turn { speed: f64, angle_rad: f64 },
    /// Drive at `speed` until the fingertips touch the table (or `max_steps`).
    Approach { speed: f64, max_steps: usize },
    /// Set the wheels to zero and wait until they have stopped.
    Stop,
    /// Move the lift to `height` at up to `speed`; done there, or stalled on the table.
    Lift { height: f64, speed: f64 },
    /// Close (or open) the gripper; done when the fingers stop.
    Grip { close: bool },
    /// Move the head to (pan, tilt) at up to `speed` °/s; done when it is there.
    Head { pan: f64, tilt: f64, speed: f64 },
    /// Set the head's target and go on at once (the head moves during the next phases).
    Look { pan: f64, tilt: f64, speed: f64 },
}

impl Phase {
    /// Applies the phase's set points when it starts.
    fn enter(&self, cmd: &mut Command) {
        match *self {
            Phase::Wait(_) => {}
            Phase::Drive { left, right, .. } => {
                cmd.left = left;
                cmd.right = right;
            }
            Phase::Turn { speed, angle_rad } => {
                let dir = angle_rad.signum();
                cmd.left = -dir * speed;
                cmd.right = dir * speed;
            }
            Phase::Approach { speed, .. } => {
                cmd.left = speed;
                cmd.right = speed;
            }
            Phase::Stop => {
                cmd.left = 0.0;
                cmd.right = 0.0;
            }
            Phase::Lift { height, speed } => {
                cmd.lift = height;
                cmd.lift_speed = speed;
            }
            Phase::Grip { close } => cmd.close = close,
            Phase::Head { pan, tilt, speed } | Phase::Look { pan, tilt, speed } => {
                cmd.pan = pan;
                cmd.tilt = tilt;
                cmd.head_speed = speed;
            }
        }
    }

    /// Whether the phase is over after `steps` readings in it, the robot having turned by
    /// `turned_rad` since it started.
    fn done(&self, robot: &Robot, world: &World, steps: usize, turned_rad: f64) -> bool {
        match *self {
            Phase::Wait(n) => steps >= n,
            Phase::Drive { steps: n, .. } => steps >= n,
            Phase::Turn { speed, angle_rad } => {
                let braking = speed * speed / world.wheel_accel / WHEELBASE_M;
                turned_rad.abs() >= angle_rad.abs() - braking || steps >= 60
            }
            Phase::Approach { max_steps, .. } => robot.in_contact(world) || steps >= max_steps,
            Phase::Stop => {
                (steps > 0 && robot.vl.abs() < 1e-3 && robot.vr.abs() < 1e-3) || steps >= 30
            }
            Phase::Lift { height, .. } => {
                let there = (robot.lift - height).abs() < 0.002 && robot.lift_v.abs() < 0.005;
                let blocked = steps > 0 && robot.lift_v == 0.0 && height < robot.lift;
                there || blocked || steps >= 80
            }
            Phase::Grip { .. } => (steps > 0 && !robot.fingers_moving) || steps >= 20,
            Phase::Head { pan, tilt, .. } => {
                let there = (robot.pan - pan).abs() < 0.3 && (robot.tilt - tilt).abs() < 0.3;
                (there && robot.pan_v.abs() < 1.0 && robot.tilt_v.abs() < 1.0) || steps >= 60
            }
            Phase::Look { .. } => true,
        }
    }
}

/// The random draws of one recording: its own ChaCha8 stream and a standard normal.
struct Dice {
    rng: ChaCha8Rng,
    normal: Normal<f64>,
}

impl Dice {
    fn new(seed: u64, rep: usize, action: usize, normal: Normal<f64>) -> Dice {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        // One stream per (rep, action): independent of how many reps the dataset has.
        rng.set_stream(((rep as u64) << 4) | action as u64);
        Dice { rng, normal }
    }

    /// Uniform in [lo, hi).
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.rng.random::<f64>()
    }

    /// `nominal` varied by up to ± `share` of itself.
    fn vary(&mut self, nominal: f64, share: f64) -> f64 {
        nominal * self.uniform(1.0 - share, 1.0 + share)
    }

    /// Uniform integer in [lo, hi].
    fn int(&mut self, lo: usize, hi: usize) -> usize {
        if hi <= lo { lo } else { self.rng.random_range(lo..=hi) }
    }

    fn chance(&mut self, p: f64) -> bool {
        self.rng.random::<f64>() < p
    }

    /// Gaussian noise with standard deviation `sd`.
    fn noise(&mut self, sd: f64) -> f64 {
        sd * self.normal.sample(&mut self.rng)
    }

    /// +1 or −1 with equal chance.
    fn sign(&mut self) -> f64 {
        if self.chance(0.5) { 1.0 } else { -1.0 }
    }
}

/// What the gripper holds at the start of a recording.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Grip {
    OpenEmpty,
    ClosedEmpty,
    Holding,
}

/// A recording's surroundings, starting pose and script.
struct Scenario {
    world: World,
    robot: Robot,
    phases: Vec<Phase>,
}

/// Draws the surroundings, with the table's front edge `distance` ahead of the sonar.
fn draw_world(d: &mut Dice, distance: f64) -> World {
    let table_x = SONAR_OFFSET_M + distance;
    let width = d.uniform(0.8, 1.4);
    let centre = d.noise(0.1);
    World {
        table_x,
        table_y: (centre - width / 2.0, centre + width / 2.0),
        table_top: d.uniform(0.04, 0.08),
        back_wall_x: table_x + d.uniform(0.9, 1.8),
        rear_wall_x: -d.uniform(1.0, 2.5),
        left_wall_y: d.uniform(1.0, 2.0),
        right_wall_y: -d.uniform(1.0, 2.0),
        object_height: d.uniform(0.03, 0.07),
        object_width_mm: d.uniform(35.0, 60.0),
        gain_left: 1.0 + d.noise(0.02),
        gain_right: 1.0 + d.noise(0.02),
        wheel_accel: d.uniform(0.5, 0.9),
        lift_accel: d.uniform(0.4, 0.8),
        head_accel: d.uniform(150.0, 300.0),
        grip_step_mm: d.uniform(12.0, 25.0),
        gyro_bias: d.noise(0.4),
    }
}

/// Draws a starting pose: heading near the table, a random head pose, the lift at `lift`, and
/// the gripper as `grip` says.
fn draw_robot(d: &mut Dice, w: &World, lift: f64, grip: Grip) -> Robot {
    let (opening_mm, grip_close, payload) = match grip {
        Grip::OpenEmpty => (GRIP_OPEN_MM, false, Payload::None),
        Grip::ClosedEmpty => (0.0, true, Payload::None),
        Grip::Holding => (w.object_width_mm, true, Payload::Held),
    };
    Robot {
        x: 0.0,
        y: 0.0,
        heading_rad: d.noise(4.0_f64.to_radians()),
        vl: 0.0,
        vr: 0.0,
        omega: 0.0,
        wheel_accel_now: 0.0,
        wheels_stalled: false,
        lift,
        lift_v: 0.0,
        lift_stalled: false,
        pan: d.uniform(-25.0, 25.0),
        pan_v: 0.0,
        tilt: d.uniform(-30.0, 10.0),
        tilt_v: 0.0,
        opening_mm,
        fingers_moving: false,
        grip_close,
        payload,
    }
}

/// Sometimes (35 %) the robot first looks down at what it is about to handle: the head turns
/// towards the front and tilts down while the next phases run.
fn glance(d: &mut Dice, r: &Robot) -> Option<Phase> {
    d.chance(0.35).then(|| Phase::Look {
        pan: r.pan * d.uniform(0.0, 0.5),
        tilt: d.uniform(-38.0, -20.0),
        speed: d.uniform(20.0, 45.0),
    })
}

/// The gripper of an action that does not use it: mostly open, sometimes closed, sometimes
/// carrying an object.
fn incidental_grip(d: &mut Dice) -> Grip {
    let u = d.uniform(0.0, 1.0);
    if u < 0.55 {
        Grip::OpenEmpty
    } else if u < 0.8 {
        Grip::ClosedEmpty
    } else {
        Grip::Holding
    }
}

/// Sets up action `action` (an index into [`ACTIONS`]): where the robot stands, what it holds,
/// and the phases it plays, all varied by `d`.
fn scenario(d: &mut Dice, action: usize) -> Scenario {
    // Touch is slow already: its idle lead-in/out is shorter so its length stays comparable.
    let longest_idle = if ACTIONS[action] == "touch" { 6 } else { 9 };
    let lead_in = d.int(2, longest_idle);
    let lead_out = d.int(2, longest_idle);
    let mut phases = vec![Phase::Wait(lead_in)];
    let (world, robot) = match ACTIONS[action] {
        "turn_left" | "turn_right" => {
            let distance = d.uniform(0.5, 1.5);
            let w = draw_world(d, distance);
            let lift = d.uniform(0.0, 0.30);
            let grip = incidental_grip(d);
            let r = draw_robot(d, &w, lift, grip);
            let dir = if ACTIONS[action] == "turn_left" { 1.0 } else { -1.0 };
            let angle = dir * d.uniform(45.0, 120.0).to_radians();
            phases.push(Phase::Turn { speed: d.vary(0.12, 0.25), angle_rad: angle });
            phases.push(Phase::Stop);
            (w, r)
        }
        "forward" | "backward" => {
            let forward = ACTIONS[action] == "forward";
            let distance = if forward { d.uniform(0.7, 1.6) } else { d.uniform(0.3, 1.2) };
            let w = draw_world(d, distance);
            let lift = d.uniform(0.0, 0.30);
            let grip = incidental_grip(d);
            let r = draw_robot(d, &w, lift, grip);
            let v = d.vary(0.22, 0.25);
            let room = if forward { (distance - 0.35).min(0.6) } else { 0.6 };
            let travel = d.uniform(0.2, room.max(0.25));
            let steps = ((travel / v / READING_INTERVAL_S).round() as usize).max(5);
            let v = if forward { v } else { -v };
            phases.push(Phase::Drive { left: v, right: v, steps });
            phases.push(Phase::Stop);
            (w, r)
        }
        "move" => {
            let distance = d.uniform(0.8, 1.6);
            let w = draw_world(d, distance);
            let lift = d.uniform(0.0, 0.30);
            let grip = incidental_grip(d);
            let r = draw_robot(d, &w, lift, grip);
            let v = d.vary(0.2, 0.25);
            let travel = d.uniform(0.15, (distance - 0.45).clamp(0.2, 0.4));
            let steps = ((travel / v / READING_INTERVAL_S).round() as usize).max(4);
            let angle = d.sign() * d.uniform(30.0, 80.0).to_radians();
            let turn = Phase::Turn { speed: d.vary(0.12, 0.25), angle_rad: angle };
            let drive = Phase::Drive { left: v, right: v, steps };
            let look = d.chance(0.3).then(|| Phase::Look {
                pan: (r.pan + angle.to_degrees() * d.uniform(0.3, 0.6)).clamp(-80.0, 80.0),
                tilt: r.tilt,
                speed: d.uniform(20.0, 45.0),
            });
            if d.chance(0.5) {
                phases.extend([drive, Phase::Stop, Phase::Wait(d.int(0, 3))]);
                phases.extend(look);
                phases.extend([turn, Phase::Stop]);
            } else {
                phases.extend(look);
                phases.extend([turn, Phase::Stop, Phase::Wait(d.int(0, 3)), drive, Phase::Stop]);
            }
            (w, r)
        }
        "head_up" | "head_down" | "head_left" | "head_right" => {
            let distance = d.uniform(0.4, 1.5);
            let w = draw_world(d, distance);
            let lift = d.uniform(0.0, 0.30);
            let grip = incidental_grip(d);
            let mut r = draw_robot(d, &w, lift, grip);
            let delta = d.uniform(15.0, 35.0);
            let sway = d.noise(2.0);
            let (pan, tilt) = match ACTIONS[action] {
                "head_up" => {
                    r.tilt = d.uniform(-35.0, 0.0);
                    (r.pan + sway, (r.tilt + delta).min(TILT_MAX_DEG))
                }
                "head_down" => {
                    r.tilt = d.uniform(-10.0, 25.0);
                    (r.pan + sway, (r.tilt - delta).max(TILT_MIN_DEG))
                }
                "head_left" => {
                    r.pan = d.uniform(-45.0, 15.0);
                    (r.pan + delta * 1.7, r.tilt + sway)
                }
                _ => {
                    r.pan = d.uniform(-15.0, 45.0);
                    (r.pan - delta * 1.7, r.tilt + sway)
                }
            };
            phases.push(Phase::Head { pan, tilt, speed: d.uniform(20.0, 45.0) });
            phases.push(Phase::Wait(d.int(3, 10)));
            (w, r)
        }
        "pick" | "put" => {
            // Docked: the fingers reach over the table top.
            let distance = d.uniform(0.06, 0.13);
            let w = draw_world(d, distance);
            let pick = ACTIONS[action] == "pick";
            // A pick sometimes starts with the gripper closed (empty) and opens it first.
            let opens_first = pick && d.chance(0.3);
            let grip = match (pick, opens_first) {
                (false, _) => Grip::Holding,
                (true, false) => Grip::OpenEmpty,
                (true, true) => Grip::ClosedEmpty,
            };
            // Starting anywhere from just above the object (or the table) to high up.
            let lowest = w.table_top + if pick { w.object_height + 0.04 } else { 0.03 };
            let lift = d.uniform(lowest, 0.30);
            let mut r = draw_robot(d, &w, lift, grip);
            if pick {
                r.payload = Payload::Below { top: w.table_top + w.object_height };
            }
            phases.extend(glance(d, &r));
            if opens_first {
                phases.extend([Phase::Grip { close: false }, Phase::Wait(d.int(0, 2))]);
            }
            let speed = d.vary(0.14, 0.25);
            let raised = (w.table_top + w.object_height + 0.03).max(0.12);
            let creep = d.chance(0.25);
            if pick && creep {
                let v = d.vary(0.04, 0.25);
                phases
                    .extend([Phase::Drive { left: v, right: v, steps: d.int(3, 6) }, Phase::Stop]);
            }
            // A pick sometimes stops just above the table; setting an object down presses it.
            let bottom = if pick && d.chance(0.4) {
                w.table_top + d.uniform(0.003, 0.008)
            } else {
                w.table_top - 0.02
            };
            phases.extend([
                Phase::Lift { height: bottom, speed },
                Phase::Wait(d.int(1, 3)),
                Phase::Grip { close: pick },
                Phase::Wait(d.int(1, 3)),
                // Up again, the beam well above the object (left on the table after a put).
                Phase::Lift { height: d.uniform(raised, 0.30), speed },
            ]);
            if !pick && creep {
                let v = -d.vary(0.04, 0.25);
                phases
                    .extend([Phase::Drive { left: v, right: v, steps: d.int(3, 6) }, Phase::Stop]);
            }
            (w, r)
        }
        "lift" => {
            // The paper's lift (its Fig. 3): the open fingers stand around an object, on the
            // table (70 %, docked) or on the floor; the robot settles, then grips the object
            // and raises it in one motion, so the gripper and the lift change together a
            // little past the middle of the recording, and holds it up.
            let docked = d.chance(0.7);
            let distance = if docked { d.uniform(0.06, 0.13) } else { d.uniform(0.5, 1.2) };
            let mut w = draw_world(d, distance);
            if !docked {
                // On the floor, with the lift at its lower limit: tall enough to reach the beam.
                w.object_height = w.object_height.max(0.05);
            }
            let support = if docked { w.table_top } else { FLOOR_M };
            let lift = if docked { w.table_top } else { 0.0 };
            let mut r = draw_robot(d, &w, lift, Grip::OpenEmpty);
            r.payload = Payload::Below { top: support + w.object_height };
            phases.extend(glance(d, &r));
            // Settling: 40 % nudge forward a few centimetres so the fingers embrace the object.
            if d.chance(0.4) {
                let v = d.vary(0.03, 0.25);
                phases
                    .extend([Phase::Drive { left: v, right: v, steps: d.int(2, 4) }, Phase::Stop]);
            }
            phases.push(Phase::Wait(d.int(4, 10)));
            let speed = d.vary(0.16, 0.25);
            let top = (lift + d.uniform(0.06, 0.14)).min(LIFT_MAX_M - 0.01);
            phases.extend([
                Phase::Grip { close: true },
                Phase::Lift { height: top, speed },
                Phase::Wait(d.int(0, 3)),
            ]);
            (w, r)
        }
        "drop" => {
            let docked = d.chance(0.5);
            let distance = if docked { d.uniform(0.06, 0.13) } else { d.uniform(0.5, 1.2) };
            let w = draw_world(d, distance);
            let low = (w.table_top + w.object_height + 0.06).max(0.12);
            let lift = d.uniform(low, 0.30);
            let r = draw_robot(d, &w, lift, Grip::Holding);
            phases.extend(glance(d, &r));
            let speed = d.vary(0.10, 0.25);
            phases.push(Phase::Wait(d.int(2, 8)));
            if d.chance(0.3) {
                let height = (lift + d.uniform(0.03, 0.08)).min(LIFT_MAX_M - 0.01);
                phases.extend([Phase::Lift { height, speed }, Phase::Wait(d.int(1, 3))]);
            }
            phases.extend([Phase::Grip { close: false }, Phase::Wait(d.int(2, 6))]);
            if d.chance(0.4) {
                phases.push(Phase::Grip { close: true });
            }
            phases.push(Phase::Wait(d.int(2, 8)));
            (w, r)
        }
        _ => {
            // touch: creep up to the table with the gripper below its top, touch, back off.
            let distance = REACH_M + d.uniform(0.05, 0.18);
            let w = draw_world(d, distance);
            let below = (w.table_top - 0.015).max(0.0);
            let grip = match incidental_grip(d) {
                Grip::Holding => Grip::ClosedEmpty,
                g => g,
            };
            let starts_low = d.chance(0.6);
            let lift = if starts_low { d.uniform(0.0, below) } else { d.uniform(0.10, 0.18) };
            let r = draw_robot(d, &w, lift, grip);
            phases.extend(glance(d, &r));
            if !starts_low {
                let height = d.uniform(0.0, below);
                phases.push(Phase::Lift { height, speed: d.vary(0.12, 0.25) });
            }
            let v = d.vary(0.08, 0.25);
            phases.extend([
                Phase::Approach { speed: v, max_steps: 60 },
                Phase::Stop,
                Phase::Wait(d.int(2, 6)),
                Phase::Drive { left: -v, right: -v, steps: d.int(4, 9) },
                Phase::Stop,
            ]);
            (w, r)
        }
    };
    phases.push(Phase::Wait(lead_out));
    Scenario { world, robot, phases }
}

/// Readings after a glitch during which the same sensor does not glitch again.
const GLITCH_GAP: usize = 5;

/// A rare one-reading fault of one sensor (a lost sonar echo, an IR flicker, a contact-switch
/// bounce). After one, the sensor stays sound for [`GLITCH_GAP`] readings: faults are isolated,
/// so a short window of readings still shows the true state by majority.
struct Glitch {
    probability: f64,
    quiet: usize,
}

impl Glitch {
    fn new(probability: f64) -> Glitch {
        Glitch { probability, quiet: 0 }
    }

    /// Whether this reading is faulty.
    fn strikes(&mut self, d: &mut Dice) -> bool {
        if self.quiet > 0 {
            self.quiet -= 1;
            false
        } else if d.chance(self.probability) {
            self.quiet = GLITCH_GAP;
            true
        } else {
            false
        }
    }
}

/// Collects the readings of one recording, adding sensor noise and rare isolated glitches.
struct Recorder {
    continuous: [Vec<f64>; CONTINUOUS],
    gripper: Vec<Option<u32>>,
    ir: Vec<Option<u32>>,
    touch: Vec<Option<u32>>,
    sonar_glitch: Glitch,
    ir_glitch: Glitch,
    touch_glitch: Glitch,
}

impl Recorder {
    fn new() -> Recorder {
        Recorder {
            continuous: std::array::from_fn(|_| Vec::with_capacity(64)),
            gripper: Vec::with_capacity(64),
            ir: Vec::with_capacity(64),
            touch: Vec::with_capacity(64),
            sonar_glitch: Glitch::new(0.005),
            ir_glitch: Glitch::new(0.012),
            touch_glitch: Glitch::new(0.006),
        }
    }

    fn len(&self) -> usize {
        self.gripper.len()
    }

    /// Reads every sensor once.
    fn record(&mut self, r: &Robot, w: &World, d: &mut Dice) {
        let sonar = r.sonar_distance(w);
        // A lost echo reads as the maximum range.
        let sonar = if self.sonar_glitch.strikes(d) {
            SONAR_MAX_M
        } else {
            (sonar + d.noise(0.004 + 0.01 * sonar)).clamp(SONAR_MIN_M, SONAR_MAX_M)
        };
        let values = [
            r.vl + d.noise(0.006),
            r.vr + d.noise(0.006),
            r.omega.to_degrees() + w.gyro_bias + d.noise(0.6),
            sonar,
            r.pan + d.noise(0.4),
            r.tilt + d.noise(0.4),
            r.lift + d.noise(0.002),
            (r.opening_mm + d.noise(0.6)).max(0.0),
            (r.current() + d.noise(0.04)).max(0.0),
        ];
        for (series, value) in self.continuous.iter_mut().zip(values) {
            series.push(value);
        }
        // The controller reports `closed` once the fingers have stopped on a close command.
        self.gripper.push(Some(u32::from(r.grip_close && !r.fingers_moving)));
        // The IR beam flickers and the contact switch bounces now and then: the state flips
        // for one reading.
        let ir_flicker = self.ir_glitch.strikes(d);
        self.ir.push(Some(u32::from(r.object_in_beam() != ir_flicker)));
        let bounce = self.touch_glitch.strikes(d);
        self.touch.push(Some(u32::from(r.in_contact(w) != bounce)));
    }

    fn finish(self) -> Vec<Series> {
        let mut series: Vec<Series> = self.continuous.into_iter().map(Series::Continuous).collect();
        series.push(Series::Discrete(self.gripper));
        series.push(Series::Discrete(self.ir));
        series.push(Series::Discrete(self.touch));
        series
    }
}

/// Plays recording `rep` of action `action` from its own random stream.
fn generate(seed: u64, rep: usize, action: usize, normal: Normal<f64>) -> RecordedObject {
    play(seed, rep, action, normal, 0).0
}

/// Recording `rep` of action `action`, followed by `idle` more readings of the robot standing
/// still where the action left it (noise and glitches go on): what a continuous session plays
/// between two actions. Returns the readings and how many of them are the recording itself.
/// The idle readings are drawn after the recording's, so the recording is the same whatever
/// `idle` is.
pub(crate) fn play_then_idle(
    seed: u64,
    rep: usize,
    action: usize,
    idle: usize,
) -> Result<(RecordedObject, usize), SourceError> {
    if action >= ACTIONS.len() {
        return Err(SourceError::Parameter(format!(
            "mira simulator: no action {action}; there are {}",
            ACTIONS.len()
        )));
    }
    let normal = Normal::new(0.0, 1.0)
        .map_err(|e| SourceError::Parameter(format!("mira simulator: noise distribution: {e}")))?;
    Ok(play(seed, rep, action, normal, idle))
}

/// [`generate`] with `idle` readings after the script ends (see [`play_then_idle`]).
fn play(
    seed: u64,
    rep: usize,
    action: usize,
    normal: Normal<f64>,
    idle: usize,
) -> (RecordedObject, usize) {
    let mut d = Dice::new(seed, rep, action, normal);
    let Scenario { world, mut robot, phases } = scenario(&mut d, action);
    let mut cmd = Command {
        left: 0.0,
        right: 0.0,
        lift: robot.lift,
        lift_speed: 0.1,
        pan: robot.pan,
        tilt: robot.tilt,
        head_speed: 30.0,
        close: robot.grip_close,
    };
    let mut rec = Recorder::new();
    rec.record(&robot, &world, &mut d);
    let mut index = 0;
    let mut entered = false;
    let mut steps = 0;
    let mut start_heading = robot.heading_rad;
    loop {
        // Finish every phase that is over (a `Look` or `Wait(0)` takes no time).
        while let Some(phase) = phases.get(index) {
            if !entered {
                phase.enter(&mut cmd);
                entered = true;
                steps = 0;
                start_heading = robot.heading_rad;
            }
            if !phase.done(&robot, &world, steps, robot.heading_rad - start_heading) {
                break;
            }
            index += 1;
            entered = false;
        }
        if index >= phases.len() || rec.len() >= MAX_READINGS {
            break;
        }
        robot.step(&cmd, &world);
        steps += 1;
        rec.record(&robot, &world, &mut d);
    }
    let recorded = rec.len();
    for _ in 0..idle {
        robot.step(&cmd, &world);
        rec.record(&robot, &world, &mut d);
    }
    let t = (0..rec.len()).map(|i| i as f64 / 10.0).collect();
    let object = RecordedObject {
        id: format!("{}-{rep:02}", ACTIONS[action]),
        label: ACTIONS[action].to_string(),
        split: None,
        t,
        series: rec.finish(),
    };
    (object, recorded)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn all(seed: u64, reps: usize) -> Vec<RecordedObject> {
        let mut sim = MiraSimulator::new(MiraConfig { seed, reps }).expect("valid config");
        let mut out = Vec::new();
        while let Some(object) = sim.next_object().expect("generates") {
            out.push(object);
        }
        out
    }

    fn index_of(name: &str) -> usize {
        sensors().iter().position(|s| s.name == name).expect("known sensor")
    }

    fn cont<'a>(o: &'a RecordedObject, name: &str) -> &'a [f64] {
        match &o.series[index_of(name)] {
            Series::Continuous(v) => v,
            Series::Discrete(_) => panic!("{name} is discrete"),
        }
    }

    fn disc(o: &RecordedObject, name: &str) -> Vec<u32> {
        match &o.series[index_of(name)] {
            Series::Discrete(v) => v.iter().map(|x| x.expect("no missing state")).collect(),
            Series::Continuous(_) => panic!("{name} is continuous"),
        }
    }

    fn of<'a>(objects: &'a [RecordedObject], label: &str) -> Vec<&'a RecordedObject> {
        let found: Vec<_> = objects.iter().filter(|o| o.label == label).collect();
        assert!(!found.is_empty(), "no {label} recordings");
        found
    }

    fn mean(v: &[f64]) -> f64 {
        v.iter().sum::<f64>() / v.len() as f64
    }

    fn median3(v: &[f64]) -> f64 {
        let mut w = v.to_vec();
        w.sort_by(f64::total_cmp);
        w[w.len() / 2]
    }

    fn first3(v: &[f64]) -> f64 {
        median3(&v[..3])
    }

    fn last3(v: &[f64]) -> f64 {
        median3(&v[v.len() - 3..])
    }

    /// The state most of the last (or first) three readings show; a glitch lasts one reading.
    fn mode3(v: &[u32], at_end: bool) -> u32 {
        let w = if at_end { &v[v.len() - 3..] } else { &v[..3] };
        u32::from(w.iter().filter(|&&x| x == 1).count() >= 2)
    }

    #[test]
    fn zero_reps_is_a_parameter_error() {
        let err = MiraSimulator::new(MiraConfig { seed: 0, reps: 0 }).expect_err("reps = 0");
        assert!(matches!(err, SourceError::Parameter(_)));
    }

    #[test]
    fn simulator_is_deterministic_and_independent_of_reps() {
        let a = all(7, 3);
        let b = all(7, 3);
        assert_eq!(a, b);
        let c = all(8, 3);
        assert_ne!(a, c);
        let small = all(0, 4);
        let large = all(0, 10);
        let pick = |objs: &[RecordedObject]| {
            objs.iter().find(|o| o.id == "lift-03").cloned().expect("lift-03 exists")
        };
        assert_eq!(pick(&small), pick(&large));
        let sim = MiraSimulator::new(MiraConfig { seed: 0, reps: 4 }).expect("valid");
        assert_eq!(sim.recording(3, 11).expect("in range"), pick(&small));
        assert!(sim.recording(4, 0).is_err());
        assert_eq!(sim.origin(), "mira simulator seed=0 reps=4");
    }

    #[test]
    fn simulator_counts_ids_and_times() {
        let sim = MiraSimulator::new(MiraConfig { seed: 1, reps: 3 }).expect("valid");
        assert_eq!(sim.object_count(), Some(42));
        assert_eq!(sim.sensors().len(), 12);
        assert_eq!(sim.sensors(), sensors().as_slice());
        let objects = all(1, 3);
        assert_eq!(objects.len(), 42);
        assert_eq!(objects[0].id, "turn_left-00");
        assert_eq!(objects[14 + 11].id, "lift-01");
        for (i, o) in objects.iter().enumerate() {
            assert_eq!(o.label, ACTIONS[i % 14]);
            assert_eq!(o.id, format!("{}-{:02}", ACTIONS[i % 14], i / 14));
            assert_eq!(o.split, None);
            assert_eq!(o.series.len(), 12);
            assert!(o.len() >= 2);
            assert_eq!(o.t[0], 0.0);
            for pair in o.t.windows(2) {
                assert!(((pair[1] - pair[0]) - 0.1).abs() < 1e-9, "{}: {pair:?}", o.id);
            }
            for s in &o.series {
                assert_eq!(s.len(), o.len(), "{}", o.id);
            }
        }
    }

    #[test]
    fn simulator_values_are_valid() {
        let meta = sensors();
        for o in all(2, 5) {
            for (s, m) in o.series.iter().zip(&meta) {
                match (s, m.kind.states()) {
                    (Series::Continuous(v), None) => {
                        assert!(v.iter().all(|x| x.is_finite()), "{} {}", o.id, m.name);
                    }
                    (Series::Discrete(v), Some(states)) => {
                        for x in v {
                            let i = x.expect("no missing state");
                            assert!((i as usize) < states.len(), "{} {}", o.id, m.name);
                        }
                    }
                    _ => panic!("{}: series kind does not match sensor {}", o.id, m.name),
                }
            }
        }
    }

    #[test]
    fn simulator_lengths_vary() {
        let objects = all(0, 20);
        let mut means = Vec::new();
        for action in ACTIONS {
            let lengths: Vec<usize> = of(&objects, action).iter().map(|o| o.len()).collect();
            let (lo, hi) = (lengths.iter().min(), lengths.iter().max());
            let (Some(&lo), Some(&hi)) = (lo, hi) else { panic!("no lengths") };
            assert!(hi > lo + 5, "{action}: lengths {lo}..{hi} hardly vary");
            assert!(lo >= 12 && hi <= 95, "{action}: lengths {lo}..{hi}");
            means.push(lengths.iter().sum::<usize>() as f64 / lengths.len() as f64);
        }
        let lo = means.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = means.iter().copied().fold(0.0, f64::max);
        assert!(hi > lo + 8.0, "mean lengths per action {means:?} hardly vary");
    }

    #[test]
    fn simulator_driving_is_plausible() {
        let objects = all(3, 20);
        for o in of(&objects, "forward") {
            let (l, r, s) =
                (cont(o, "wheel_left_mps"), cont(o, "wheel_right_mps"), cont(o, "sonar_m"));
            let positive = l.iter().zip(r).filter(|(a, b)| **a > 0.02 && **b > 0.02).count();
            let negative = l.iter().zip(r).filter(|(a, b)| **a < -0.02 || **b < -0.02).count();
            assert!(positive > 3 * negative.max(1), "{}: wheels not mostly forward", o.id);
            assert!(last3(s) < first3(s) - 0.1, "{}: sonar did not fall", o.id);
        }
        for o in of(&objects, "backward") {
            let (l, r, s) =
                (cont(o, "wheel_left_mps"), cont(o, "wheel_right_mps"), cont(o, "sonar_m"));
            assert!(mean(l) < -0.03 && mean(r) < -0.03, "{}: wheels not backward", o.id);
            assert!(last3(s) > first3(s) + 0.1, "{}: sonar did not rise", o.id);
        }
        for (label, sign) in [("turn_left", 1.0), ("turn_right", -1.0)] {
            for o in of(&objects, label) {
                let (l, r) = (cont(o, "wheel_left_mps"), cont(o, "wheel_right_mps"));
                assert!(sign * mean(l) < -0.02 && sign * mean(r) > 0.02, "{}: wheels", o.id);
                assert!(sign * mean(cont(o, "gyro_yaw_dps")) > 5.0, "{}: yaw", o.id);
            }
        }
        for o in of(&objects, "move") {
            let (l, r) = (cont(o, "wheel_left_mps"), cont(o, "wheel_right_mps"));
            assert!(l.iter().zip(r).any(|(a, b)| *a > 0.05 && *b > 0.05), "{}: no drive", o.id);
            assert!(cont(o, "gyro_yaw_dps").iter().any(|w| w.abs() > 15.0), "{}: no turn", o.id);
        }
        for o in of(&objects, "touch") {
            let touch = disc(o, "touch");
            assert!(touch.windows(2).any(|w| w == [1, 1]), "{}: never touched", o.id);
            assert!(mode3(&touch, true) == 0, "{}: still touching at the end", o.id);
            let l = cont(o, "wheel_left_mps");
            // Thresholds well above the wheel noise (sd 6 mm/s), below the slowest creep.
            let first_back = l.iter().position(|v| *v < -0.045).expect("backs off");
            assert!(l[..first_back].iter().any(|v| *v > 0.045), "{}: no approach", o.id);
        }
    }

    #[test]
    fn simulator_manipulation_is_plausible() {
        let objects = all(4, 20);
        for o in of(&objects, "pick") {
            let lift = cont(o, "lift_m");
            let (lo, at) = lift
                .iter()
                .enumerate()
                .map(|(i, v)| (*v, i))
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .expect("readings");
            assert!(at > 0 && at < lift.len() - 1, "{}: lift minimum at an end", o.id);
            assert!(first3(lift) > lo + 0.03 && last3(lift) > lo + 0.03, "{}: lift", o.id);
            assert!(disc(o, "gripper").contains(&0), "{}: never open", o.id);
            assert_eq!(disc(o, "gripper").last(), Some(&1), "{}: gripper not closed", o.id);
            assert_eq!(mode3(&disc(o, "ir_beam"), false), 0, "{}: IR starts blocked", o.id);
            assert_eq!(mode3(&disc(o, "ir_beam"), true), 1, "{}: IR not blocked", o.id);
            assert!(last3(cont(o, "grip_mm")) < 62.0, "{}: fingers not closed", o.id);
        }
        for o in of(&objects, "put") {
            assert_eq!(disc(o, "gripper").first(), Some(&1), "{}: starts open", o.id);
            assert_eq!(disc(o, "gripper").last(), Some(&0), "{}: gripper not open", o.id);
            assert_eq!(mode3(&disc(o, "ir_beam"), false), 1, "{}: IR starts clear", o.id);
            assert_eq!(mode3(&disc(o, "ir_beam"), true), 0, "{}: IR ends blocked", o.id);
        }
        for o in of(&objects, "lift") {
            let lift = cont(o, "lift_m");
            assert!(last3(lift) > first3(lift) + 0.05, "{}: did not raise", o.id);
            let gripper = disc(o, "gripper");
            assert_eq!(gripper.first(), Some(&0), "{}: starts open", o.id);
            assert_eq!(gripper.last(), Some(&1), "{}: ends closed", o.id);
            // The fingers close on the object before the lift leaves its starting height.
            let closed = gripper.iter().position(|s| *s == 1).expect("closes");
            let rising = lift.iter().position(|&h| h > first3(lift) + 0.02).expect("rises");
            assert!(closed <= rising, "{}: raised before gripping", o.id);
            assert_eq!(mode3(&disc(o, "ir_beam"), true), 1, "{}: lost the object", o.id);
        }
        for o in of(&objects, "drop") {
            assert_eq!(mode3(&disc(o, "ir_beam"), false), 1, "{}: IR starts clear", o.id);
            assert_eq!(mode3(&disc(o, "ir_beam"), true), 0, "{}: IR ends blocked", o.id);
        }
    }

    #[test]
    fn simulator_head_moves_are_plausible() {
        let objects = all(5, 20);
        for (label, sensor, sign) in [
            ("head_up", "head_tilt_deg", 1.0),
            ("head_down", "head_tilt_deg", -1.0),
            ("head_left", "head_pan_deg", 1.0),
            ("head_right", "head_pan_deg", -1.0),
        ] {
            for o in of(&objects, label) {
                let v = cont(o, sensor);
                assert!(sign * (last3(v) - first3(v)) > 10.0, "{}: {sensor}", o.id);
            }
        }
    }

    /// The indices `round(linspace(0, len − 1, t))` (DESIGN.md 2.1), rounding half away from 0.
    fn pick_indices(len: usize, t: usize) -> Vec<usize> {
        (0..t).map(|i| (i as f64 * (len - 1) as f64 / (t - 1) as f64).round() as usize).collect()
    }

    /// Leave-one-out accuracy of 1-nearest-neighbour on resampled, min-max scaled recordings.
    fn one_nn_accuracy(objects: &[RecordedObject]) -> f64 {
        const T: usize = 10;
        let meta = sensors();
        let mut rows: Vec<Vec<f64>> = objects
            .iter()
            .map(|o| {
                let idx = pick_indices(o.len(), T);
                let mut row = Vec::with_capacity(meta.len() * T);
                for s in &o.series {
                    for &i in &idx {
                        row.push(match s {
                            Series::Continuous(v) => v[i],
                            Series::Discrete(v) => f64::from(v[i].unwrap_or(0)),
                        });
                    }
                }
                row
            })
            .collect();
        for s in 0..meta.len() {
            let cols = s * T..(s + 1) * T;
            let values = rows.iter().flat_map(|r| r[cols.clone()].to_vec());
            let (lo, hi) = values
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| (lo.min(x), hi.max(x)));
            for row in &mut rows {
                for x in &mut row[cols.clone()] {
                    *x = if hi > lo { (*x - lo) / (hi - lo) } else { 0.0 };
                }
            }
        }
        let mut correct = 0;
        for (i, row) in rows.iter().enumerate() {
            let nearest = rows
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != i)
                .map(|(j, other)| {
                    let d: f64 = row.iter().zip(other).map(|(a, b)| (a - b) * (a - b)).sum();
                    (d, j)
                })
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .map(|(_, j)| j)
                .expect("more than one object");
            if objects[nearest].label == objects[i].label {
                correct += 1;
            }
        }
        correct as f64 / objects.len() as f64
    }

    /// The class-mean dFr trend (t = 1 … T−1) of the pair (`a`, `b`) for each class, computed
    /// independently of the miner: picked time points, discrete states encoded as
    /// `(i + 0.5) / k`, continuous sensors min-max scaled over every object (the `whole`
    /// mode), ε = 0.01.
    fn class_mean_trends(objects: &[RecordedObject], a: &str, b: &str) -> Vec<(String, Vec<f64>)> {
        const T: usize = 10;
        const EPS: f64 = 0.01;
        let meta = sensors();
        let column = |o: &RecordedObject, name: &str| -> Vec<f64> {
            let k = index_of(name);
            let idx = pick_indices(o.len(), T);
            match &o.series[k] {
                Series::Continuous(v) => idx.iter().map(|&i| v[i]).collect(),
                Series::Discrete(v) => {
                    let states = meta[k].kind.states().map_or(1, <[String]>::len) as f64;
                    idx.iter().map(|&i| (f64::from(v[i].unwrap_or(0)) + 0.5) / states).collect()
                }
            }
        };
        let scaled = |name: &str| -> Vec<Vec<f64>> {
            let cols: Vec<Vec<f64>> = objects.iter().map(|o| column(o, name)).collect();
            if matches!(objects[0].series[index_of(name)], Series::Discrete(_)) {
                return cols;
            }
            let (lo, hi) = cols
                .iter()
                .flatten()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &x| (lo.min(x), hi.max(x)));
            cols.into_iter()
                .map(|c| {
                    c.into_iter()
                        .map(|x| if hi > lo { (x - lo) / (hi - lo) } else { 0.0 })
                        .collect()
                })
                .collect()
        };
        let (xa, xb) = (scaled(a), scaled(b));
        let mut out: Vec<(String, Vec<f64>)> = Vec::new();
        for action in ACTIONS {
            let mut sum = [0.0; T - 1];
            let mut n = 0.0;
            for (i, _) in objects.iter().enumerate().filter(|(_, o)| o.label == action) {
                let r: Vec<f64> = (0..T)
                    .map(|t| {
                        let (x, y) = (xa[i][t], xb[i][t]);
                        (x.min(y) + EPS) / (x.max(y) + EPS)
                    })
                    .collect();
                for t in 0..T - 1 {
                    sum[t] += (r[t] / r[t + 1]).ln();
                }
                n += 1.0;
            }
            out.push((action.to_string(), sum.iter().map(|s| s / n).collect()));
        }
        out
    }

    /// The 1-based t of a trend's peak, `argmax_t |dFr_t|` (first on ties).
    fn peak_t(trend: &[f64]) -> usize {
        let mut best = 0;
        for (t, v) in trend.iter().enumerate() {
            if v.abs() > trend[best].abs() {
                best = t;
            }
        }
        best + 1
    }

    /// The paper's Fig. 3 arises from the simulated motion: lift grips the object and raises
    /// it past the middle of the recording, so the class-mean (lift_m, gripper) trend peaks at
    /// t = 6; put (lowering, opening, raising empty) peaks elsewhere.
    #[test]
    fn lift_grips_and_raises_mid_action() {
        for seed in [0, 1, 2] {
            let objects = all(seed, 20);
            let trends = class_mean_trends(&objects, "lift_m", "gripper");
            let trend = |class: &str| &trends.iter().find(|(c, _)| c == class).expect("class").1;
            let (lift, put) = (trend("lift"), trend("put"));
            assert_eq!(peak_t(lift), 6, "seed {seed}: lift's (lift_m, gripper) trend {lift:?}");
            assert_ne!(peak_t(put), 6, "seed {seed}: put's (lift_m, gripper) trend {put:?}");
        }
    }

    #[test]
    fn simulator_actions_are_not_trivially_separable() {
        for seed in [0, 1] {
            let objects = all(seed, 20);
            assert_eq!(objects.len(), 280);
            let accuracy = one_nn_accuracy(&objects);
            println!("seed {seed}: 1-NN leave-one-out accuracy {:.1} %", 100.0 * accuracy);
            assert!(accuracy > 0.30, "1-NN accuracy {accuracy} is near chance");
            assert!(accuracy < 1.0, "1-NN accuracy {accuracy}: trivially separable");
        }
    }
}
