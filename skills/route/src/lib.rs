//! `route`: the learned clip insertion policy (the paper's low-level policy). Each tick it
//! runs the route head through the host on the TCP height (the host binds the encoder
//! features of the head's cameras from its blackboard, so they never cross the plugin
//! boundary), and sends the tanh-Gaussian's mean (or a
//! sample) as a gripper-frame twist. A head whose graph takes `cord_from` also gets the way the
//! cord comes into the clip, from the task's clip estimates ([`tether_skill_api::cord_from`]);
//! one whose graph takes `tcp_in_clip` gets the TCP in the clip's estimated frame
//! ([`tether_skill_api::tcp_in_clip`]); one whose graph takes `presses` gets the presses made
//! since this call began ([`tether_skill_api::presses`]).
//! It stops when its own check says the cord is in; it never asks for simulator truth.

use serde::Deserialize;
use tether_skill_api::{
    export_plugin, ClipEstimate, Ending, Hardware, Level, Pose, PressCounter, Primitive,
    SkillError, StartBox, Status, Tensor, Twist4,
};

/// Configuration (`[primitives.route]`).
#[derive(Debug, Clone, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// The head's model name among the host's models.
    pub model: String,
    /// Sample from the Gaussian instead of taking its mean.
    pub sample: bool,
    /// With `sample`: the factor on the head's standard deviation (1 = the head's own).
    pub sample_scale: f64,
    /// With `sample`: the correlation of one tick's draw with the last (0 = independent draws;
    /// near 1 a draw holds through the call, so one try differs from the next as a whole).
    pub sample_correlation: f64,
    /// Most ticks before giving up (the paper: 50).
    pub max_ticks: u32,
    /// Success check: the TCP at least this far past the clip along its slot (m) ...
    pub success_past: f64,
    /// ... within this distance of the slot axis (m) ...
    pub success_lateral: f64,
    /// ... and below this height (m) ...
    pub success_height: f64,
    /// ... while the head holds still: every translation of tanh(mean) below this (in units
    /// of the action scale) ...
    pub success_still: f64,
    /// ... for this many consecutive ticks.
    pub success_ticks: u32,
    /// Farthest the TCP may get from the clip, horizontally in the clip estimate's frame (m),
    /// before the route gives up; 0: no limit. Its demonstrations start about 5 cm before the
    /// clip and end 5-9 cm past it, and a policy that drags the cord much further can leave
    /// it outside the top camera's view, where no `pickup` finds its marker again.
    pub max_distance: f64,
    /// Before its first tick, carry the TCP straight up and into `start_box` when it is not
    /// already there: a retry after a failed try then starts where the route's demonstrations
    /// start (and where `pickup`'s carry leaves it), not low over the clip's lips where the
    /// last try ended, a state the demonstrations never start from.
    pub return_to_start: bool,
    /// The start box `return_to_start` carries to (the paper's by default; give it the box of
    /// `[primitives.pickup]`).
    pub start_box: StartBox,
}

impl Default for Config {
    fn default() -> Self {
        // The demonstrations end with the cord pressed in, drawn 5-9 cm past the clip at 3 mm
        // height, and the operator holding still; they hold still nowhere else. So "in" is
        // the arm where an inserted cord leaves it and the policy itself choosing to stop.
        Self {
            model: "route_head".into(),
            sample: false,
            sample_scale: 1.0,
            sample_correlation: 0.0,
            max_ticks: 50,
            success_past: 0.05,
            success_lateral: 0.02,
            success_height: 0.008,
            success_still: 0.15,
            success_ticks: 2,
            max_distance: 0.0,
            return_to_start: false,
            start_box: StartBox::default(),
        }
    }
}

/// What the head's manifest says the plugin needs.
#[derive(Debug, Clone, Deserialize)]
struct HeadManifest {
    head: HeadTable,
    #[serde(default)]
    inputs: Vec<InputSpec>,
}

/// One graph input of the head's manifest (`[[inputs]]`): only its name matters here.
#[derive(Debug, Clone, Deserialize)]
struct InputSpec {
    name: String,
}

/// How far outside its start box (m, on each axis) the TCP may be for `return_to_start` to
/// leave it where it is: a `pickup` carry lands within a few millimetres of its target.
const IN_BOX_MARGIN: f64 = 0.01;

/// The graph input of the cord's direction (2-D, gripper frame).
const CORD_FROM: &str = "cord_from";

/// The graph input of the TCP in the clip's estimated frame (x, y along and across the slot,
/// yaw relative to it).
const TCP_IN_CLIP: &str = "tcp_in_clip";

/// The graph input of the presses made since this route began
/// ([`tether_skill_api::presses`]): a retry is told from a first try.
const PRESSES: &str = "presses";

#[derive(Debug, Clone, Deserialize)]
struct HeadTable {
    cameras: Vec<String>,
    action_scale: Vec<f64>,
}

/// The learned route primitive.
pub struct Route {
    config: Config,
    head: Option<HeadTable>,
    /// Whether the head's graph takes [`CORD_FROM`].
    cord_from: bool,
    /// Whether the head's graph takes [`TCP_IN_CLIP`].
    tcp_in_clip: bool,
    /// Whether the head's graph takes [`PRESSES`].
    presses: bool,
    /// Presses since `start`, counted whether or not the head reads them.
    counter: PressCounter,
    clip: Option<ClipEstimate>,
    ticks: u32,
    in_for: u32,
    /// The last tick's standard-normal draws (`sample_correlation` carries them on).
    draw: Option<[f64; 4]>,
    /// The lowest TCP height (m) seen over the clip's slot this call (for the call's log line).
    lowest_over_slot: f64,
    /// Whether this call has passed its `return_to_start` check.
    returned: bool,
}

impl Route {
    /// The TCP at position `p` along and across the estimated slot and its height (m), if the
    /// clip is known.
    fn in_slot_frame(&self, p: [f64; 3]) -> Option<[f64; 3]> {
        let c = self.clip?;
        let [along, across, _] = tether_skill_api::tcp_in_clip(&c, p[0], p[1], 0.0);
        Some([along, across, p[2]])
    }

    /// Logs how the call ended, at debug level: what a user tuning the success check compares
    /// with the simulator's truth.
    fn log_end(&self, hw: &Hardware<'_>, ending: &str, presses: u32) {
        let [along, across, z] = self
            .in_slot_frame(hw.tcp_pose().position)
            .unwrap_or([f64::NAN; 3]);
        hw.log(
            Level::Debug,
            &format!(
                "route {ending} after {} ticks: {presses} presses, lowest over the slot {:.1} mm, \
                 ends {:.1} mm along the slot, {:.1} mm across, {:.1} mm up",
                self.ticks,
                self.lowest_over_slot * 1e3,
                along * 1e3,
                across * 1e3,
                z * 1e3
            ),
        );
    }

    /// Carries the TCP straight up to the start box's height and then to a start drawn from
    /// it, unless it is within the box already (or the clip is unknown); whether it moved.
    fn carry_to_start(&self, hw: &mut Hardware<'_>) -> Result<bool, SkillError> {
        let Some(clip) = self.clip else {
            return Ok(false);
        };
        let tcp = hw.tcp_pose();
        let b = &self.config.start_box;
        if b.contains(&clip, tcp.position, IN_BOX_MARGIN) {
            return Ok(false);
        }
        // Up first, so that the cord comes off the clip's lips instead of being swept across
        // its jaws on the way back.
        let [x, y, z] = tcp.position;
        hw.move_to(Pose::from_xyz_yaw(x, y, z.max(b.height), tcp.yaw()))?;
        let start = b.sample(&clip, hw);
        hw.move_to(start)?;
        hw.log(
            Level::Debug,
            &format!(
                "route: back to its start box from ({x:.3}, {y:.3}, {z:.3}) to ({:.3}, {:.3}, {:.3})",
                start.position[0], start.position[1], start.position[2]
            ),
        );
        Ok(true)
    }

    /// Whether the TCP sits where an inserted cord leaves it (clip estimate, not truth).
    fn looks_in(&self, hw: &Hardware<'_>) -> bool {
        let Some([along, across, z]) = self.in_slot_frame(hw.tcp_pose().position) else {
            return false;
        };
        along > self.config.success_past
            && across.abs() < self.config.success_lateral
            && z < self.config.success_height
    }
}

impl Primitive for Route {
    const NAME: &'static str = "route";
    const DESCRIPTION: &'static str =
        "learned clip insertion: wrist-camera features and z through the route head (tanh-Gaussian twist)";
    type Config = Config;

    fn new(config: Config) -> Result<Self, SkillError> {
        if config.max_ticks == 0 || config.success_ticks == 0 {
            return Err(SkillError::config(
                "max_ticks and success_ticks must be at least 1",
            ));
        }
        if !(config.sample_scale.is_finite() && config.sample_scale >= 0.0) {
            return Err(SkillError::config(format!(
                "sample_scale must be a finite number >= 0, not {}",
                config.sample_scale
            )));
        }
        if !(config.max_distance.is_finite() && config.max_distance >= 0.0) {
            return Err(SkillError::config(format!(
                "max_distance must be a finite distance >= 0 m (0: no limit), not {}",
                config.max_distance
            ))
            .at_key("max_distance"));
        }
        config.start_box.check("route")?;
        if !(0.0..1.0).contains(&config.sample_correlation) {
            return Err(SkillError::config(format!(
                "sample_correlation must be in [0, 1), not {}",
                config.sample_correlation
            )));
        }
        Ok(Self {
            config,
            head: None,
            cord_from: false,
            tcp_in_clip: false,
            presses: false,
            counter: PressCounter::new(),
            clip: None,
            ticks: 0,
            in_for: 0,
            draw: None,
            lowest_over_slot: f64::INFINITY,
            returned: false,
        })
    }

    fn start(&mut self, hw: &mut Hardware<'_>) -> Result<(), SkillError> {
        let text = hw.model_manifest(&self.config.model)?;
        let m: HeadManifest = toml::from_str(&text).map_err(|e| {
            SkillError::config(format!(
                "route: the manifest of {:?} has no usable [head]: {e}",
                self.config.model
            ))
        })?;
        if m.head.action_scale.len() != 4 || m.head.cameras.is_empty() {
            return Err(SkillError::config(format!(
                "route: {:?} needs 4 action scales and at least one camera",
                self.config.model
            )));
        }
        self.head = Some(m.head);
        self.cord_from = m.inputs.iter().any(|i| i.name == CORD_FROM);
        self.tcp_in_clip = m.inputs.iter().any(|i| i.name == TCP_IN_CLIP);
        self.presses = m.inputs.iter().any(|i| i.name == PRESSES);
        // Per call, as each demonstration starts counting at the route start.
        self.counter = PressCounter::new();
        self.clip = hw.clip(hw.current_clip());
        self.ticks = 0;
        self.in_for = 0;
        self.draw = None;
        self.lowest_over_slot = f64::INFINITY;
        self.returned = false;
        Ok(())
    }

    fn tick(&mut self, hw: &mut Hardware<'_>) -> Result<Status, SkillError> {
        let head = self
            .head
            .clone()
            .ok_or_else(|| SkillError::other("route: tick before start"))?;
        if self.config.return_to_start && !self.returned {
            self.returned = true;
            if self.carry_to_start(hw)? {
                // The head reads the cameras of the next tick, taken at the start.
                return Ok(Status::Running);
            }
        }
        if self.ticks >= self.config.max_ticks {
            let presses = self.counter.observe(hw.tcp_pose().position[2]);
            self.log_end(hw, "failed", presses);
            return Ok(Status::Failed(format!("not in after {} ticks", self.ticks)));
        }
        self.ticks += 1;
        let tcp = hw.tcp_pose();
        let presses = self.counter.observe(tcp.position[2]);
        // The pose this tick already read: no second call to the host.
        if let Some([along, across, z]) = self.in_slot_frame(tcp.position) {
            let away = along.hypot(across);
            if self.config.max_distance > 0.0 && away > self.config.max_distance {
                self.log_end(hw, "gave up", presses);
                return Ok(Status::Failed(format!(
                    "left the clip: the TCP is {:.0} mm from it (max_distance {:.0} mm)",
                    away * 1e3,
                    self.config.max_distance * 1e3
                )));
            }
            // Over the slot: from just before the clip to the success point, within its width.
            if (-0.01..=self.config.success_past).contains(&along)
                && across.abs() < self.config.success_lateral
            {
                self.lowest_over_slot = self.lowest_over_slot.min(z);
            }
        }
        let mut inputs = vec![Tensor::new("z", &[1, 1], vec![tcp.position[2] as f32])];
        if self.cord_from {
            let k = hw.current_clip();
            let v = tether_skill_api::cord_from_clip(|i| hw.clip(i), k, tcp.yaw()).ok_or_else(
                || {
                    SkillError::unavailable(format!(
                        "route: {:?} reads the way the cord comes in, and the task has no clip {k}",
                        self.config.model
                    ))
                },
            )?;
            inputs.push(Tensor::new(
                CORD_FROM,
                &[1, 2],
                vec![v[0] as f32, v[1] as f32],
            ));
        }
        if self.tcp_in_clip {
            let k = hw.current_clip();
            let p = tether_skill_api::tcp_in_clip_of(
                |i| hw.clip(i),
                k,
                (tcp.position[0], tcp.position[1], tcp.yaw()),
            )
            .ok_or_else(|| {
                SkillError::unavailable(format!(
                    "route: {:?} reads the TCP in the clip's frame, and the task has no clip {k}",
                    self.config.model
                ))
            })?;
            inputs.push(Tensor::new(
                TCP_IN_CLIP,
                &[1, 3],
                p.iter().map(|v| *v as f32).collect(),
            ));
        }
        if self.presses {
            inputs.push(Tensor::new(PRESSES, &[1, 1], vec![presses as f32]));
        }
        let out = hw.infer_head(&self.config.model, inputs)?;
        let get = |name: &str| -> Result<Vec<f32>, SkillError> {
            out.iter()
                .find(|t| t.name.as_str() == name)
                .map(|t| t.data.clone())
                .filter(|d| d.len() == 4)
                .ok_or_else(|| SkillError::other(format!("route: the head gave no 4-D {name:?}")))
        };
        let mean = get("mean")?;
        let log_std = get("log_std")?;
        let mut z = [0f64; 4];
        if self.config.sample {
            // An AR(1) process: each tick's draw stays standard normal whatever the correlation.
            let rho = self.config.sample_correlation;
            for (k, zk) in z.iter_mut().enumerate() {
                let e = hw.random_normal();
                *zk = match self.draw {
                    Some(last) => rho * last[k] + (1.0 - rho * rho).sqrt() * e,
                    None => e,
                };
            }
            self.draw = Some(z);
        }
        let mut a = [0f64; 4];
        for k in 0..4 {
            let noise = (log_std[k] as f64).exp() * self.config.sample_scale * z[k];
            a[k] = (mean[k] as f64 + noise).tanh() * head.action_scale[k];
        }
        hw.send_twist(Twist4 {
            vx: a[0],
            vy: a[1],
            vz: a[2],
            wz: a[3],
        })?;
        let still = mean[..3]
            .iter()
            .all(|m| (*m as f64).tanh().abs() < self.config.success_still);
        if still && self.looks_in(hw) {
            self.in_for += 1;
            if self.in_for >= self.config.success_ticks {
                self.log_end(hw, "succeeded", presses);
                return Ok(Status::Succeeded);
            }
        } else {
            self.in_for = 0;
        }
        Ok(Status::Running)
    }

    fn stop(&mut self, _hw: &mut Hardware<'_>, _ending: &Ending) {
        self.head = None;
    }
}

export_plugin! { primitives: [Route], selectors: [] }

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_defaults_and_errors() {
        let r = tether_skill_api::testing::build_primitive::<Route>("").expect("defaults");
        assert_eq!(r.config.max_ticks, 50);
        assert!(!r.config.sample);
        let e = tether_skill_api::testing::build_primitive::<Route>("temperature = 2")
            .err()
            .expect("unknown key");
        assert!(e.to_string().contains("temperature"), "{e}");
    }

    /// A route head's manifest, with `cord_from` among its graph inputs or not.
    fn manifest(cord_from: bool) -> String {
        let extra = if cord_from {
            "[[inputs]]\nname = \"cord_from\"\nshape = [-1, 2]\n"
        } else {
            ""
        };
        format!(
            "[[inputs]]\nname = \"z\"\nshape = [-1, 1]\n{extra}\
             [head]\ncameras = [\"wrist45\"]\naction_scale = [0.1, 0.1, 0.1, 0.5]\n"
        )
    }

    /// The head's answer: vy = the y of `cord_from` where given (else 0), so the twist shows
    /// what the plugin passed.
    fn echo(inputs: &[Tensor]) -> Vec<Tensor> {
        let vy = inputs
            .iter()
            .find(|t| t.name.as_str() == CORD_FROM)
            .map_or(0.0, |t| t.data[1]);
        vec![
            Tensor::new("mean", &[1, 4], vec![0.0, vy.atanh(), 0.0, 0.0]),
            Tensor::new("log_std", &[1, 4], vec![-1.0; 4]),
        ]
    }

    fn first_vy(cord_from: bool, current_clip: usize, tcp_yaw: f64) -> f64 {
        use tether_skill_api::testing::FakeHardware;
        let clip = |x: f64, y: f64| ClipEstimate {
            position: [x, y, 0.0],
            yaw: 0.0,
            marker: [0, 0, 0],
        };
        let mut hw = FakeHardware::default();
        // The clip before is behind and to the left (+y) of clip 1.
        hw.clips = vec![clip(0.0, 0.1), clip(0.1, 0.0)];
        hw.current_clip = current_clip;
        hw.pose = tether_skill_api::Pose::from_xyz_yaw(0.1, 0.0, 0.05, tcp_yaw);
        first_twist(&mut hw, manifest(cord_from), echo).vy / 0.1
    }

    /// The first twist the plugin sends on `hw` with a route head of `manifest` answering as
    /// `run` does.
    fn first_twist(
        hw: &mut tether_skill_api::testing::FakeHardware,
        manifest: String,
        run: fn(&[Tensor]) -> Vec<Tensor>,
    ) -> Twist4 {
        match twists_on(hw, manifest, run, "", 1).first() {
            Some(t) => *t,
            None => panic!("no twist: {:?}", hw.commands.first()),
        }
    }

    /// The twists a route built from `config` sends in `ticks` ticks on `hw`, with a route
    /// head of `manifest` answering as `run` does.
    fn twists_on(
        hw: &mut tether_skill_api::testing::FakeHardware,
        manifest: String,
        run: fn(&[Tensor]) -> Vec<Tensor>,
        config: &str,
        ticks: usize,
    ) -> Vec<Twist4> {
        use tether_skill_api::host::PrimitiveHandle;
        use tether_skill_api::testing::{Command, FakeModel};
        hw.models = vec![FakeModel {
            name: "route_head".into(),
            manifest,
            run,
        }];
        let mut h = PrimitiveHandle::in_process(
            tether_skill_api::testing::build_primitive::<Route>(config).expect("config"),
        );
        h.start(hw).expect("start");
        for _ in 0..ticks {
            h.tick(hw).expect("tick");
        }
        hw.commands
            .iter()
            .filter_map(|c| match c {
                Command::Twist(t) => Some(*t),
                _ => None,
            })
            .collect()
    }

    /// The twists of a route built from `config` in `ticks` ticks over a head answering as
    /// `echo`, on a fake host whose generator starts from its fixed seed.
    fn twists(config: &str, ticks: usize) -> Vec<Twist4> {
        let mut hw = tether_skill_api::testing::FakeHardware::default();
        hw.clips = vec![ClipEstimate {
            position: [0.0, 0.0, 0.0],
            yaw: 0.0,
            marker: [0, 0, 0],
        }];
        hw.pose = tether_skill_api::Pose::from_xyz_yaw(0.1, 0.0, 0.05, 0.0);
        twists_on(&mut hw, manifest(false), echo, config, ticks)
    }

    #[test]
    fn a_sampling_route_draws_around_the_mean_from_the_hosts_generator() {
        // The head's mean is 0 on every axis: the mean route sends no motion at all.
        let mean = twists("", 20);
        assert_eq!(mean.len(), 20);
        assert!(mean
            .iter()
            .all(|t| t.vx == 0.0 && t.vy == 0.0 && t.wz == 0.0));
        let drawn = twists("sample = true", 20);
        assert_eq!(drawn.len(), 20);
        // Each draw differs, within the head's std (exp(-1) of the scale, so a few sigma).
        let vx: Vec<f64> = drawn.iter().map(|t| t.vx / 0.1).collect();
        assert!(vx.windows(2).all(|w| w[0] != w[1]), "{vx:?}");
        assert!(
            vx.iter()
                .all(|v| v.abs() < (4.0f64 * (-1.0f64).exp()).tanh()),
            "{vx:?}"
        );
        let spread = (vx.iter().map(|v| v * v).sum::<f64>() / vx.len() as f64).sqrt();
        assert!(spread > 0.15 && spread < 0.6, "rms {spread}");
        // The same generator gives the same draws: an episode replays from its seed.
        assert_eq!(drawn, twists("sample = true", 20));
    }

    #[test]
    fn correlated_draws_hold_through_a_call_and_the_scale_widens_them() {
        // The lag-1 correlation of the drawn vx, measured in atanh space (the draw itself).
        let lag1 = |config: &str| {
            let z: Vec<f64> = twists(&format!("max_ticks = 400\n{config}"), 400)
                .iter()
                .map(|t| (t.vx / 0.1).atanh() / (-1.0f64).exp())
                .collect();
            let m = z.iter().sum::<f64>() / z.len() as f64;
            let var = z.iter().map(|v| (v - m).powi(2)).sum::<f64>();
            let cov = z.windows(2).map(|w| (w[0] - m) * (w[1] - m)).sum::<f64>();
            assert_eq!(z.len(), 400);
            (cov / var, (var / z.len() as f64).sqrt())
        };
        let (independent, sd) = lag1("sample = true");
        assert!(independent.abs() < 0.15, "lag-1 {independent}");
        assert!((sd - 1.0).abs() < 0.15, "sd {sd}");
        let (held, sd) = lag1("sample = true\nsample_correlation = 0.9");
        assert!(held > 0.75, "lag-1 {held}");
        // Each tick's draw stays standard normal however it is carried on.
        assert!((sd - 1.0).abs() < 0.35, "sd {sd}");
        let (_, wide) = lag1("sample = true\nsample_scale = 2.0");
        assert!((wide - 2.0).abs() < 0.3, "sd {wide}");
        // A scale of 0 is the mean route.
        assert_eq!(
            twists("sample = true\nsample_scale = 0.0", 5),
            twists("", 5)
        );
    }

    #[test]
    fn gives_up_when_the_tcp_is_further_from_the_clip_than_max_distance() {
        // The clip at the origin, the TCP 10 cm past it: within reach of 0.2 m and of no
        // limit, beyond 0.05 m.
        let first_status = |config: &str| {
            let (cmds, status) = commands_from(config, [0.1, 0.0, 0.05], 1);
            let sent = cmds
                .iter()
                .filter(|c| matches!(c, tether_skill_api::testing::Command::Twist(_)))
                .count();
            (status, sent)
        };
        assert_eq!(first_status(""), (Status::Running, 1));
        assert_eq!(first_status("max_distance = 0.2"), (Status::Running, 1));
        match first_status("max_distance = 0.05") {
            (Status::Failed(why), 0) => {
                assert!(
                    why.contains("left the clip") && why.contains("100 mm"),
                    "{why}"
                )
            }
            other => panic!("{other:?}"),
        }
        for bad in ["max_distance = -0.1", "max_distance = inf"] {
            let e = tether_skill_api::testing::build_primitive::<Route>(bad)
                .err()
                .unwrap_or_else(|| panic!("{bad} was accepted"));
            assert!(e.to_string().contains("max_distance"), "{bad}: {e}");
        }
    }

    #[test]
    fn sampling_knobs_out_of_range_are_refused_by_name() {
        for (bad, name) in [
            ("sample_correlation = 1.0", "sample_correlation"),
            ("sample_correlation = -0.1", "sample_correlation"),
            ("sample_scale = -1.0", "sample_scale"),
            ("sample_scale = nan", "sample_scale"),
        ] {
            let e = tether_skill_api::testing::build_primitive::<Route>(bad)
                .err()
                .unwrap_or_else(|| panic!("{bad} was accepted"));
            assert!(e.to_string().contains(name), "{bad}: {e}");
        }
    }

    /// The head's answer to a `tcp_in_clip` input: vx, vy = its x and y (else 0).
    fn echo_pose(inputs: &[Tensor]) -> Vec<Tensor> {
        let (x, y) = inputs
            .iter()
            .find(|t| t.name.as_str() == TCP_IN_CLIP)
            .map_or((0.0, 0.0), |t| (t.data[0], t.data[1]));
        vec![
            Tensor::new("mean", &[1, 4], vec![x.atanh(), y.atanh(), 0.0, 0.0]),
            Tensor::new("log_std", &[1, 4], vec![-1.0; 4]),
        ]
    }

    #[test]
    fn the_tcp_in_the_clips_estimated_frame_reaches_a_head_that_takes_it() {
        use tether_skill_api::testing::FakeHardware;
        let run = |takes: bool| {
            let mut hw = FakeHardware::default();
            // A clip whose slot runs along +y; the TCP 3 cm along it and 1 cm to its left.
            hw.clips = vec![ClipEstimate {
                position: [0.1, 0.2, 0.0],
                yaw: std::f64::consts::FRAC_PI_2,
                marker: [0, 0, 0],
            }];
            hw.pose = tether_skill_api::Pose::from_xyz_yaw(0.09, 0.23, 0.05, 1.5);
            let extra = if takes {
                "[[inputs]]\nname = \"tcp_in_clip\"\nshape = [-1, 3]\n"
            } else {
                ""
            };
            let manifest = format!(
                "[[inputs]]\nname = \"z\"\nshape = [-1, 1]\n{extra}\
                 [head]\ncameras = [\"wrist45\"]\naction_scale = [0.1, 0.1, 0.1, 0.5]\n"
            );
            let t = first_twist(&mut hw, manifest, echo_pose);
            (t.vx / 0.1, t.vy / 0.1)
        };
        let (x, y) = run(true);
        assert!(
            (x - 0.03).abs() < 1e-5 && (y - 0.01).abs() < 1e-5,
            "{x} {y}"
        );
        // A head without the input gets none.
        assert_eq!(run(false), (0.0, 0.0));
    }

    /// The head's answer to a `presses` input: vx = a tenth of it.
    fn echo_presses(inputs: &[Tensor]) -> Vec<Tensor> {
        let n = inputs
            .iter()
            .find(|t| t.name.as_str() == PRESSES)
            .map_or(0.0, |t| t.data[0]);
        vec![
            Tensor::new("mean", &[1, 4], vec![(n / 10.0).atanh(), 0.0, 0.0, 0.0]),
            Tensor::new("log_std", &[1, 4], vec![-1.0; 4]),
        ]
    }

    #[test]
    fn the_presses_since_the_call_began_reach_a_head_that_takes_them() {
        use tether_skill_api::host::PrimitiveHandle;
        use tether_skill_api::testing::{Command, FakeHardware, FakeModel};
        let mut hw = FakeHardware::default();
        hw.models = vec![FakeModel {
            name: "route_head".into(),
            manifest: "[[inputs]]\nname = \"z\"\nshape = [-1, 1]\n\
                       [[inputs]]\nname = \"presses\"\nshape = [-1, 1]\n\
                       [head]\ncameras = [\"wrist45\"]\naction_scale = [0.1, 0.1, 0.1, 0.5]\n"
                .into(),
            run: echo_presses,
        }];
        let mut h = PrimitiveHandle::in_process(
            tether_skill_api::testing::build_primitive::<Route>("").expect("defaults"),
        );
        let seen = |h: &mut PrimitiveHandle, hw: &mut FakeHardware, zs: &[f64]| {
            let mut out = Vec::new();
            for z in zs {
                hw.pose = tether_skill_api::Pose::from_xyz_yaw(0.1, 0.2, *z, 0.0);
                h.tick(hw).expect("tick");
                match hw.commands.last() {
                    Some(Command::Twist(t)) => out.push((t.vx / 0.01).round() as i32),
                    other => panic!("no twist: {other:?}"),
                }
            }
            out
        };
        h.start(&mut hw).expect("start");
        // Hover, press, draw at the table, lift clear, press again.
        assert_eq!(
            seen(&mut h, &mut hw, &[0.03, 0.004, 0.003, 0.04, 0.003]),
            [0, 1, 1, 1, 2]
        );
        // A new call counts from nothing.
        h.start(&mut hw).expect("start");
        assert_eq!(seen(&mut h, &mut hw, &[0.03, 0.003]), [0, 1]);
    }

    #[test]
    fn the_cords_direction_reaches_a_head_that_takes_it_in_the_gripper_frame() {
        // Clip 1: the clip before lies behind and to the left: +y in a gripper facing +x ...
        let vy = first_vy(true, 1, 0.0);
        assert!((vy - 0.1 / 0.1f64.hypot(0.1)).abs() < 1e-5, "{vy}");
        // ... and to its right once the gripper faces -y (turned 90 degrees right): behind it
        // lies +y, and -x of the table on its right.
        let vy = first_vy(true, 1, -std::f64::consts::FRAC_PI_2);
        assert!((vy + 0.1 / 0.1f64.hypot(0.1)).abs() < 1e-5, "{vy}");
        // The first clip: the cord comes from -x of the table, straight behind.
        assert!(first_vy(true, 0, 0.0).abs() < 1e-6);
        // A head without the input gets none (its graph would refuse it).
        assert_eq!(first_vy(false, 1, 0.0), 0.0);
    }

    /// The commands a route built from `config` gives in `ticks` ticks from a TCP at `tcp`
    /// over a clip at the origin along +x, and how its last tick ended.
    fn commands_from(
        config: &str,
        tcp: [f64; 3],
        ticks: u32,
    ) -> (Vec<tether_skill_api::testing::Command>, Status) {
        use tether_skill_api::testing::{FakeHardware, FakeModel};
        let mut hw = FakeHardware::default();
        hw.clips = vec![ClipEstimate {
            position: [0.0, 0.0, 0.0],
            yaw: 0.0,
            marker: [0, 0, 0],
        }];
        hw.pose = Pose::from_xyz_yaw(tcp[0], tcp[1], tcp[2], 0.0);
        hw.models = vec![FakeModel {
            name: "route_head".into(),
            manifest: manifest(false),
            run: echo,
        }];
        let last = hw.run::<Route>(config, ticks).expect("run");
        (hw.commands, last)
    }

    #[test]
    fn a_retry_from_over_the_clip_goes_up_and_back_into_its_start_box_first() {
        use tether_skill_api::testing::Command;
        let box_ = "return_to_start = true\nstart_box = { size = [0.02, 0.02, 0.01] }\n";
        // Where a failed try ends: 4 cm past the clip, 3 mm over the table.
        let (cmds, end) = commands_from(&format!("{box_}max_ticks = 3"), [0.04, 0.0, 0.003], 10);
        let moves: Vec<Pose> = cmds
            .iter()
            .filter_map(|c| match c {
                Command::Move(p) => Some(*p),
                _ => None,
            })
            .collect();
        assert_eq!(moves.len(), 2, "{cmds:?}");
        // Straight up over where it was, to the box's height ...
        let up = moves[0].position;
        assert!(
            (up[0] - 0.04).abs() < 1e-12 && up[1].abs() < 1e-12,
            "{up:?}"
        );
        assert!((up[2] - 0.10).abs() < 1e-12, "{up:?}");
        // ... then into the box: 5 cm beyond the clip, 10 cm up, within 1 cm and 5 mm.
        let start = moves[1].position;
        assert!(
            (start[0] - 0.05).abs() <= 0.01 && start[1].abs() <= 0.01,
            "{start:?}"
        );
        assert!((start[2] - 0.10).abs() <= 0.005, "{start:?}");
        // Both moves come before any twist, and the policy still gets all its ticks.
        assert!(matches!(cmds[0], Command::Move(_)) && matches!(cmds[1], Command::Move(_)));
        assert_eq!(cmds.len(), 2 + 3, "{cmds:?}");
        assert_eq!(end, Status::Failed("not in after 3 ticks".into()));

        // Already in the box (where pickup's carry leaves it): no move at all.
        let (cmds, _) = commands_from(&format!("{box_}max_ticks = 3"), [0.052, 0.004, 0.1], 10);
        assert!(
            cmds.iter().all(|c| matches!(c, Command::Twist(_))),
            "{cmds:?}"
        );
        assert_eq!(cmds.len(), 3);
        // Off by default: a retry starts where the last try ended.
        let (cmds, _) = commands_from("max_ticks = 3", [0.04, 0.0, 0.003], 10);
        assert!(
            cmds.iter().all(|c| matches!(c, Command::Twist(_))),
            "{cmds:?}"
        );
    }

    #[test]
    fn a_start_box_no_route_start_can_mean_is_refused_naming_the_key() {
        let e = tether_skill_api::testing::build_primitive::<Route>(
            "return_to_start = true\nstart_box = { height = 0.5 }",
        )
        .err()
        .expect("refused");
        assert!(e.to_string().contains("start_box"), "{e}");
    }
}
