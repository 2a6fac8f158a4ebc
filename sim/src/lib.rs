//! # tether-sim
//!
//! A deterministic, physically based stand-in for the cable-routing work cell of Luo et al.:
//! a 1 m poly cord fixed at one end, clips with a 1 cm slot and a retaining lip, a parallel
//! gripper on a 4-DoF Cartesian-controlled arm, and four cameras (two on the wrist, a calibrated
//! top camera and a side camera).
//!
//! Units are SI (metres, seconds, radians, kilograms, newtons). The table frame has x to the
//! right, y forward (away from the robot), z up; the table top is z = 0.
//!
//! ## Physics
//! The cord is an XPBD rod with "small steps" substepping (0.25 ms by default): every substep
//! integrates gravity and damping, solves bending (a direct pentadiagonal solve), the grasp,
//! then *all* distance constraints at once (a direct tridiagonal solve), capsule contacts
//! against the table, clip jaws,
//! compliant lips, the shoulder under the lips of a clip the cord is clipped into (it yields
//! above the clip's pull-out force) and the fingers, more distance-and-contact passes when
//! anything touches, and finally Coulomb friction on positions. See `ARCHITECTURE.md` for why
//! each choice was made.
//!
//! ## Images
//! A small rasteriser renders the four cameras: supersampled, Gouraud-shaded, with the
//! shadows of the cord and arm on the table and sensor noise; [`Scene::randomise_look`] draws
//! an episode's light, colours, noise and camera mounts from a seed.
//!
//! ## What a real robot offers too
//! | call | real robot | notes |
//! |---|---|---|
//! | [`Sim::tcp_pose`], [`Sim::tcp_velocity`] | yes | proprioception |
//! | [`Sim::command_twist`], [`Sim::move_to`], [`Sim::stop`], [`Sim::arm_idle`] | yes | Cartesian impedance controller |
//! | [`Sim::close_gripper`], [`Sim::open_gripper`], [`Sim::gripper_width`], [`Sim::holding`] | yes | holding is inferred from the finger gap |
//! | [`Sim::render`], [`Sim::camera_model`] | yes | images; calibration of each camera |
//! | [`Sim::step`], [`Sim::step_for`], [`Sim::time`] | no: time passes by itself | |
//! | [`Sim::truth`], [`Sim::cable`], [`Sim::clips`], [`Sim::fix_particle`] | **no** | evaluation and demonstrators only |
//!
//! ## Example
//! ```
//! use rand::SeedableRng;
//! use tether_sim::{CameraId, Scene, Sim};
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
//! let scene = Scene::sample_layout(3, &mut rng);
//! let mut sim = Sim::new(scene, 3)?;
//! sim.step_for(0.2);
//! let side = sim.render(CameraId::Side);
//! assert_eq!((side.width, side.height), (128, 128));
//! assert!(sim.truth().routed.iter().all(|r| !r), "nothing is routed at the start");
//! # Ok::<(), tether_sim::SimError>(())
//! ```

pub mod appearance;
pub mod arm;
pub mod cable;
pub mod camera;
pub mod clip;
pub mod error;
pub mod geom;
pub mod params;
pub mod render;
pub mod scene;
pub mod sim;

pub use appearance::Appearance;
pub use arm::Twist4;
pub use camera::{CameraId, CameraModel, CameraSpec, Intrinsics, Mount};
pub use error::SimError;
pub use geom::{Pose4, Vec3};
pub use params::{ArmLimits, ClipGeometry, CordParams, GripperParams, SolverParams};
pub use render::Image;
pub use scene::{CameraRig, ClipSpec, CordLay, CordShape, CordSpec, Marker, Scene};
pub use sim::{GraspState, Sim, Truth};
