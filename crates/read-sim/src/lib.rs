//! # read-sim: the built-in simulated manipulation benchmark
//!
//! The READ paper measures success on RLBench, which cannot run here. This crate is the
//! project's own suite, close to RLBench in what matters to an image-based motion planner:
//! one fixed RGB-D camera, a 7-DoF Franka Emika Panda driven through inverse kinematics,
//! 6D end-effector orientation, grasping, contact, several valid ways to do a task, and a
//! success test decided by a physics engine (see `BENCHMARK.md`).
//!
//! ## Pieces
//!
//! - [`robot`]: the Panda from its published modified-DH (Craig) parameters, Franka's joint
//!   position and velocity limits, the TCP 0.1034 m past the flange, a damped-least-squares
//!   IK (active-set joint limits, null-space pull away from them, warm start), and the
//!   collision geometry: link capsules, a hand box and two finger boxes.
//! - [`scene`]: a [`Scene`] is a task, a seed, objects (shape, pose, colour, [`Dynamics`],
//!   grasp region), the fixed "front" camera ([`read_motion::Camera`]) and the robot's start
//!   posture. [`Scene::sample`] is deterministic: the same seed gives the same scene, bit
//!   for bit.
//! - [`render`]: one ray per pixel, cast with parry3d against a BVH of the scene's shapes;
//!   depth is the camera-frame z of the first hit, colour the albedo with Lambert shading.
//!   The arm is drawn in its start posture.
//! - [`physics`]: a rapier3d world per episode. Arm links are kinematic bodies following
//!   the executed joint trajectory (so they push things), pushable objects never sleep,
//!   drawers and button caps slide on prismatic joints, lids and tap levers turn on
//!   revolute joints (both with limits, damping and springs), and a grasp is a fixed joint
//!   made when the fingers close on an object's grasp region (across it, for bars). A held
//!   object pulled more than 1 cm or 0.3 rad out of place slips out of the fingers, and
//!   an object is at rest (the settle rule) below 2 cm/s and 0.3 rad/s. Speculative
//!   contacts start 1 mm apart (rapier's 2 cm would close insert_peg's 2 mm clearance).
//! - [`execute()`]: a camera-frame [`read_motion::Motion`] is turned into world poses, each
//!   solved by IK; poses that miss (1 cm / 5 deg) or would break a joint velocity limit
//!   are skipped, more than 10 of them is "out of control", any touch of a static obstacle
//!   or an overlap deeper than 5 mm with a part on a joint (forcing it where its joint
//!   does not let it go) is a collision, and success is tested at every pose boundary and
//!   after a 1 s settle.
//!   The [`Outcome`] always names its reason.
//! - [`task`] and [`expert`]: twelve tasks (RT, PB, PC, PR, RW, OD, then SB, SL, CB, TT,
//!   PK, IP) with seeded samplers, success conditions and scripted, randomised experts
//!   whose demonstrations are kept only when their own execution succeeds.
//!
//! ## Example
//!
//! ```
//! use read_sim::{ExecuteConfig, ExpertConfig, RenderConfig, Scene, Task, demonstrate, execute, render_scene};
//!
//! // A scene from a seed, and what the camera sees.
//! let scene = Scene::sample(Task::RT, 7, 64)?;
//! let obs = render_scene(&scene, &RenderConfig::standard());
//! assert_eq!(obs.rgb.len(), 64 * 64 * 3);
//! assert_eq!(obs.depth.len(), 64 * 64);
//!
//! // The scripted expert's demonstration, then executing it as a planner's camera-frame
//! // output: the same motion succeeds again.
//! let demo = demonstrate(&scene, &ExpertConfig::standard())?;
//! let motion = demo.motion.to_camera(&scene.camera)?;
//! let outcome = execute(&scene, &motion, &ExecuteConfig::standard())?;
//! assert!(outcome.is_success(), "{}", outcome.reason());
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

mod error;
pub mod execute;
pub mod expert;
pub mod physics;
pub mod render;
pub mod robot;
pub mod scene;
pub mod stats;
pub mod task;

pub use error::SimError;
pub use execute::{ExecuteConfig, InvalidPose, Outcome, Verdict, execute, execute_world};
pub use expert::{Demonstration, ExpertConfig, demonstrate};
pub use render::{RayScene, RenderConfig, RgbdImage, render_scene, render_scene_at};
pub use robot::{IkConfig, IkSolution, Joints, Panda};
pub use scene::{Dynamics, GraspRegion, Part, Scene, SceneObject, Shape, front_camera};
pub use stats::SuccessRate;
pub use task::{Task, TaskGoal, WorldState};
