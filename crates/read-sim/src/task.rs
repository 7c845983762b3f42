//! The tasks: their codes, seeded scene samplers and success conditions.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::str::FromStr;

use crate::error::SimError;
use crate::scene::{Dynamics, GraspRegion, Part, SceneObject, Shape};

mod part2;
pub use part2::*;

/// The implemented tasks of BENCHMARK.md.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Task {
    /// reach_target: touch the red sphere among two of other colours.
    RT,
    /// push_button: press a button's cap down by 8 mm.
    PB,
    /// pick_up_cup: grasp the red cup (a blue one beside it) and lift it 10 cm.
    PC,
    /// put_in_bin: carry a cube over the bin's wall and drop it in.
    PR,
    /// reach_around_wall: reach a target behind a wall, around its left or right end.
    RW,
    /// open_drawer: grasp the handle and pull the drawer out 12 cm.
    OD,
    /// stack_blocks: put the red block on the green one (distractor blocks around).
    SB,
    /// slide_block: push a block into a target square marked on the table.
    SL,
    /// close_box: push a hinged lid shut (under 10 degrees from closed).
    CB,
    /// turn_tap: grasp a tap's lever and turn it 80 degrees either way.
    TT,
    /// put_knife_on_board: grasp a thin bar across its axis and lay it along a board.
    PK,
    /// insert_peg: pick up a peg and insert it 3 cm into a hole with 2 mm clearance.
    IP,
}

impl Task {
    /// Every implemented task, in table order.
    pub const ALL: [Task; 12] = [
        Task::RT,
        Task::PB,
        Task::PC,
        Task::PR,
        Task::RW,
        Task::OD,
        Task::SB,
        Task::SL,
        Task::CB,
        Task::TT,
        Task::PK,
        Task::IP,
    ];

    /// The first six tasks (part 1 of the benchmark), whose average is Avg6.
    pub const FIRST_SIX: [Task; 6] = [Task::RT, Task::PB, Task::PC, Task::PR, Task::RW, Task::OD];

    /// The two-letter code.
    pub fn code(&self) -> &'static str {
        match self {
            Task::RT => "RT",
            Task::PB => "PB",
            Task::PC => "PC",
            Task::PR => "PR",
            Task::RW => "RW",
            Task::OD => "OD",
            Task::SB => "SB",
            Task::SL => "SL",
            Task::CB => "CB",
            Task::TT => "TT",
            Task::PK => "PK",
            Task::IP => "IP",
        }
    }

    /// The RLBench-style name.
    pub fn name(&self) -> &'static str {
        match self {
            Task::RT => "reach_target",
            Task::PB => "push_button",
            Task::PC => "pick_up_cup",
            Task::PR => "put_in_bin",
            Task::RW => "reach_around_wall",
            Task::OD => "open_drawer",
            Task::SB => "stack_blocks",
            Task::SL => "slide_block",
            Task::CB => "close_box",
            Task::TT => "turn_tap",
            Task::PK => "put_knife_on_board",
            Task::IP => "insert_peg",
        }
    }

    /// A per-task salt so that the same seed gives unrelated scenes in different tasks.
    fn salt(&self) -> u64 {
        match self {
            Task::RT => 0x5254_0000_0000_0001,
            Task::PB => 0x5042_0000_0000_0002,
            Task::PC => 0x5043_0000_0000_0003,
            Task::PR => 0x5052_0000_0000_0004,
            Task::RW => 0x5257_0000_0000_0005,
            Task::OD => 0x4f44_0000_0000_0006,
            Task::SB => 0x5342_0000_0000_0007,
            Task::SL => 0x534c_0000_0000_0008,
            Task::CB => 0x4342_0000_0000_0009,
            Task::TT => 0x5454_0000_0000_000a,
            Task::PK => 0x504b_0000_0000_000b,
            Task::IP => 0x4950_0000_0000_000c,
        }
    }

    /// The random stream of this task's scene sampler for a seed.
    pub fn scene_rng(&self, seed: u64) -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(seed ^ self.salt())
    }

    /// Samples the objects and goal of a scene (everything else is fixed).
    pub fn sample_objects(&self, seed: u64) -> (Vec<SceneObject>, TaskGoal) {
        let mut rng = self.scene_rng(seed);
        match self {
            Task::RT => sample_reach_target(&mut rng),
            Task::PB => sample_push_button(&mut rng),
            Task::PC => sample_pick_up_cup(&mut rng),
            Task::PR => sample_put_in_bin(&mut rng),
            Task::RW => sample_reach_around_wall(&mut rng),
            Task::OD => sample_open_drawer(&mut rng),
            Task::SB => sample_stack_blocks(&mut rng),
            Task::SL => sample_slide_block(&mut rng),
            Task::CB => sample_close_box(&mut rng),
            Task::TT => sample_turn_tap(&mut rng),
            Task::PK => sample_put_knife_on_board(&mut rng),
            Task::IP => sample_insert_peg(&mut rng),
        }
    }
}

impl std::fmt::Display for Task {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.code())
    }
}

impl FromStr for Task {
    type Err = SimError;
    fn from_str(s: &str) -> Result<Self, SimError> {
        let upper = s.trim().to_ascii_uppercase();
        Task::ALL
            .iter()
            .find(|t| t.code() == upper || t.name().eq_ignore_ascii_case(s.trim()))
            .copied()
            .ok_or_else(|| SimError::UnknownTask(s.to_string()))
    }
}

/// What has to hold for success, referring to scene objects by index.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum TaskGoal {
    /// The TCP is within `radius` of the object's centre.
    Touch {
        /// Object index.
        object: usize,
        /// Distance threshold (metres).
        radius: f64,
    },
    /// The articulated object's joint position has reached at least `distance`: travel
    /// along a prismatic axis (metres) or rotation about a revolute one (radians).
    Displace {
        /// Object index.
        object: usize,
        /// Joint position threshold (metres or radians).
        distance: f64,
    },
    /// The revolute object has turned at least `angle` radians either way.
    Turn {
        /// Object index.
        object: usize,
        /// Angle threshold (radians).
        angle: f64,
    },
    /// The object's centre is at least `height` above its start.
    Lift {
        /// Object index.
        object: usize,
        /// Height threshold (metres).
        height: f64,
    },
    /// The object's centre lies inside a world box and the gripper does not hold it.
    InRegion {
        /// Object index.
        object: usize,
        /// Box centre (world).
        centre: [f64; 3],
        /// Box half extents (world axes).
        half_extents: [f64; 3],
    },
    /// The object rests on a support after the settle rule: neither moves, the gripper does
    /// not hold it, and it lies over the support's top face (see [`Support`]).
    RestsOn {
        /// Object index.
        object: usize,
        /// What it must rest on.
        support: Support,
    },
}

/// What "resting on" means for [`TaskGoal::RestsOn`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Support {
    /// Index of the supporting object.
    pub object: usize,
    /// Half extents of the support's top box in its own frame (its top face is at local
    /// z = `half_extents[2]`).
    pub half_extents: [f64; 3],
    /// The points at +-`reach` along the resting object's local x axis (its length) must
    /// both lie over the top face (0: its centre only).
    pub reach: f64,
    /// Highest the resting object's centre may be above the top face (metres).
    pub height: f64,
}

/// The state a success condition looks at.
#[derive(Debug, Clone)]
pub struct WorldState {
    /// World TCP pose.
    pub tcp: Isometry3<f64>,
    /// Current world pose of every scene object.
    pub object_poses: Vec<Isometry3<f64>>,
    /// Start world pose of every scene object.
    pub start_poses: Vec<Isometry3<f64>>,
    /// Joint position of every articulated object: travel along a prismatic axis (metres),
    /// angle about a revolute one (radians); 0 for others.
    pub joint_position: Vec<f64>,
    /// Whether every object is at rest by the physics' settle rule.
    pub at_rest: Vec<bool>,
    /// The object the gripper holds, if any.
    pub grasped: Option<usize>,
}

impl TaskGoal {
    /// Whether the goal holds in `state`.
    pub fn is_met(&self, state: &WorldState) -> bool {
        match *self {
            TaskGoal::Touch { object, radius } => {
                (state.tcp.translation.vector - state.object_poses[object].translation.vector)
                    .norm()
                    <= radius
            }
            TaskGoal::Displace { object, distance } => state.joint_position[object] >= distance,
            TaskGoal::Turn { object, angle } => state.joint_position[object].abs() >= angle,
            TaskGoal::Lift { object, height } => {
                state.object_poses[object].translation.z - state.start_poses[object].translation.z
                    >= height
            }
            TaskGoal::InRegion { object, centre, half_extents } => {
                let p = state.object_poses[object].translation.vector;
                state.grasped != Some(object)
                    && (0..3).all(|i| (p[i] - centre[i]).abs() <= half_extents[i])
            }
            TaskGoal::RestsOn { object, support } => {
                let pose = &state.object_poses[object];
                let top = state.object_poses[support.object];
                let h = support.half_extents;
                let over = |point: Point3<f64>| {
                    let local = top.inverse_transform_point(&point);
                    local.x.abs() <= h[0] && local.y.abs() <= h[1]
                };
                let ends = [-support.reach, support.reach].map(|r| pose * Point3::new(r, 0.0, 0.0));
                let centre = top.inverse_transform_point(&Point3::from(pose.translation.vector));
                let above = centre.z - h[2];
                state.grasped != Some(object)
                    && state.at_rest[object]
                    && state.at_rest[support.object]
                    && ends.into_iter().all(over)
                    && (0.0..=support.height).contains(&above)
            }
        }
    }
}

/// Colours used by the samplers (linear RGB).
pub mod colours {
    /// The target red.
    pub const RED: [f32; 3] = [0.85, 0.08, 0.08];
    /// Distractor / secondary colours (none of them red).
    pub const OTHERS: [[f32; 3]; 5] =
        [[0.1, 0.65, 0.15], [0.1, 0.25, 0.85], [0.9, 0.8, 0.1], [0.6, 0.15, 0.7], [0.1, 0.7, 0.75]];
    /// Blue (the other cup).
    pub const BLUE: [f32; 3] = [0.1, 0.25, 0.85];
    /// Grey of static furniture.
    pub const GREY: [f32; 3] = [0.45, 0.45, 0.48];
    /// Dark grey (button housing).
    pub const DARK: [f32; 3] = [0.2, 0.2, 0.22];
    /// Wall colour.
    pub const WALL: [f32; 3] = [0.55, 0.5, 0.62];
    /// Cabinet colour.
    pub const CABINET: [f32; 3] = [0.5, 0.36, 0.22];
    /// Drawer front colour.
    pub const DRAWER: [f32; 3] = [0.7, 0.52, 0.32];
    /// Handle colour.
    pub const HANDLE: [f32; 3] = [0.15, 0.15, 0.15];
    /// The green of stack_blocks' base block and slide_block's target square.
    pub const GREEN: [f32; 3] = [0.1, 0.65, 0.15];
    /// close_box's box.
    pub const BOX: [f32; 3] = [0.3, 0.35, 0.6];
    /// close_box's lid (yellow on the blue box: the open lid faces away from the light, and
    /// a lighter blue was lost in the box at 64 x 64).
    pub const LID: [f32; 3] = [0.95, 0.8, 0.25];
    /// The end caps of turn_tap's lever.
    pub const LEVER: [f32; 3] = [0.7, 0.7, 0.72];
    /// The knife's blade.
    pub const BLADE: [f32; 3] = [0.85, 0.85, 0.9];
    /// The cutting board (green-grey, unlike the table's wood).
    pub const BOARD: [f32; 3] = [0.3, 0.5, 0.35];
    /// insert_peg's block.
    pub const HOLE_BLOCK: [f32; 3] = [0.2, 0.35, 0.75];
}

fn single(shape: Shape, colour: [f32; 3]) -> Vec<Part> {
    vec![Part { shape, local: Isometry3::identity(), colour }]
}

fn yaw(angle: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), angle)
}

/// Radius of the reach targets.
pub const TARGET_RADIUS: f64 = 0.03;
/// How close (centre distance) the TCP must come to a target to touch it.
pub const TOUCH_RADIUS: f64 = 0.035;

fn sample_reach_target(rng: &mut ChaCha8Rng) -> (Vec<SceneObject>, TaskGoal) {
    let mut centres: Vec<Vector3<f64>> = Vec::new();
    while centres.len() < 3 {
        let c = Vector3::new(
            rng.random_range(0.32..0.62),
            rng.random_range(-0.28..0.28),
            rng.random_range(0.06..0.38),
        );
        if centres.iter().all(|o| (o - c).norm() >= 0.12) {
            centres.push(c);
        }
    }
    let mut palette = colours::OTHERS.to_vec();
    let a = palette.remove(rng.random_range(0..palette.len()));
    let b = palette.remove(rng.random_range(0..palette.len()));
    let colour_list = [colours::RED, a, b];
    let names = ["target", "distractor1", "distractor2"];
    let objects = (0..3)
        .map(|i| SceneObject {
            name: names[i].into(),
            pose: Isometry3::translation(centres[i].x, centres[i].y, centres[i].z),
            parts: single(Shape::Sphere { radius: TARGET_RADIUS }, colour_list[i]),
            dynamics: Dynamics::Marker,
            grasp: None,
        })
        .collect();
    (objects, TaskGoal::Touch { object: 0, radius: TOUCH_RADIUS })
}

/// Travel of the button cap needed for success (metres).
pub const BUTTON_PRESS_DEPTH: f64 = 0.008;
/// Height of the button housing's top face.
pub const BUTTON_HOUSING_TOP: f64 = 0.03;
/// Half height of the button cap.
pub const BUTTON_CAP_HALF_HEIGHT: f64 = 0.01;
/// Radius of the button cap.
pub const BUTTON_CAP_RADIUS: f64 = 0.02;

fn sample_push_button(rng: &mut ChaCha8Rng) -> (Vec<SceneObject>, TaskGoal) {
    let x = rng.random_range(0.35..0.62);
    let y = rng.random_range(-0.25..0.25);
    let turn = rng.random_range(-PI..PI);
    let housing = SceneObject {
        name: "housing".into(),
        pose: Isometry3::from_parts(Translation3::new(x, y, BUTTON_HOUSING_TOP / 2.0), yaw(turn)),
        parts: single(
            Shape::Cuboid { half_extents: [0.04, 0.04, BUTTON_HOUSING_TOP / 2.0] },
            colours::DARK,
        ),
        dynamics: Dynamics::Static,
        grasp: None,
    };
    let cap = SceneObject {
        name: "button".into(),
        pose: Isometry3::translation(x, y, BUTTON_HOUSING_TOP + BUTTON_CAP_HALF_HEIGHT),
        parts: single(
            Shape::Cylinder { half_height: BUTTON_CAP_HALF_HEIGHT, radius: BUTTON_CAP_RADIUS },
            colours::RED,
        ),
        dynamics: Dynamics::Prismatic {
            axis: [0.0, 0.0, -1.0],
            lower: 0.0,
            upper: 0.015,
            mass: 0.05,
            damping: 2.0,
            stiffness: 30.0,
        },
        grasp: None,
    };
    (vec![housing, cap], TaskGoal::Displace { object: 1, distance: BUTTON_PRESS_DEPTH })
}

/// Cup radius.
pub const CUP_RADIUS: f64 = 0.03;
/// Cup half height.
pub const CUP_HALF_HEIGHT: f64 = 0.05;
/// Lift needed for success.
pub const CUP_LIFT: f64 = 0.10;

fn cup(name: &str, x: f64, y: f64, colour: [f32; 3]) -> SceneObject {
    SceneObject {
        name: name.into(),
        pose: Isometry3::translation(x, y, CUP_HALF_HEIGHT),
        parts: single(Shape::Cylinder { half_height: CUP_HALF_HEIGHT, radius: CUP_RADIUS }, colour),
        dynamics: Dynamics::Dynamic { mass: 0.15, friction: 0.8 },
        grasp: Some(GraspRegion {
            local: Isometry3::translation(0.0, 0.0, 0.015),
            half_extents: [0.015, 0.015, 0.035],
            width: 2.0 * CUP_RADIUS,
            closing_axis: None,
        }),
    }
}

fn sample_pick_up_cup(rng: &mut ChaCha8Rng) -> (Vec<SceneObject>, TaskGoal) {
    let x = rng.random_range(0.4..0.6);
    let y = rng.random_range(-0.2..0.2);
    let dir = rng.random_range(-PI..PI);
    let dist = rng.random_range(0.13..0.18);
    let bx = (x + dist * dir.cos()).clamp(0.3, 0.7);
    let by = (y + dist * dir.sin()).clamp(-0.32, 0.32);
    (
        vec![cup("red cup", x, y, colours::RED), cup("blue cup", bx, by, colours::BLUE)],
        TaskGoal::Lift { object: 0, height: CUP_LIFT },
    )
}

/// Half edge of the cube.
pub const CUBE_HALF: f64 = 0.02;
/// Inner half width of the bin.
pub const BIN_INNER_HALF: f64 = 0.08;
/// Height of the bin's walls.
pub const BIN_WALL_HEIGHT: f64 = 0.08;
/// Thickness of the bin's walls and floor.
pub const BIN_WALL: f64 = 0.01;

fn sample_put_in_bin(rng: &mut ChaCha8Rng) -> (Vec<SceneObject>, TaskGoal) {
    // Cube and bin on opposite sides (left/right chosen at random), far enough apart.
    let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
    let cube_xy = [rng.random_range(0.38..0.58), side * rng.random_range(0.05..0.22)];
    let bin_xy = [rng.random_range(0.42..0.6), -side * rng.random_range(0.12..0.24)];
    let turn = rng.random_range(-0.5..0.5);
    let cube = SceneObject {
        name: "cube".into(),
        pose: Isometry3::from_parts(
            Translation3::new(cube_xy[0], cube_xy[1], CUBE_HALF),
            yaw(turn),
        ),
        parts: single(Shape::Cuboid { half_extents: [CUBE_HALF; 3] }, colours::RED),
        dynamics: Dynamics::Dynamic { mass: 0.1, friction: 0.8 },
        grasp: Some(GraspRegion {
            local: Isometry3::identity(),
            half_extents: [0.012, 0.012, 0.018],
            width: 2.0 * CUBE_HALF,
            closing_axis: None,
        }),
    };
    let h = BIN_WALL_HEIGHT / 2.0;
    let o = BIN_INNER_HALF + BIN_WALL / 2.0;
    let long = BIN_INNER_HALF + BIN_WALL;
    let t = BIN_WALL / 2.0;
    let part = |x: f64, y: f64, z: f64, hx: f64, hy: f64, hz: f64| Part {
        shape: Shape::Cuboid { half_extents: [hx, hy, hz] },
        local: Isometry3::translation(x, y, z),
        colour: colours::GREY,
    };
    let bin = SceneObject {
        name: "bin".into(),
        pose: Isometry3::translation(bin_xy[0], bin_xy[1], 0.0),
        parts: vec![
            part(0.0, 0.0, t, long, long, t),
            part(o, 0.0, h, t, long, h),
            part(-o, 0.0, h, t, long, h),
            part(0.0, o, h, long, t, h),
            part(0.0, -o, h, long, t, h),
        ],
        dynamics: Dynamics::Static,
        grasp: None,
    };
    let goal = TaskGoal::InRegion {
        object: 0,
        centre: [bin_xy[0], bin_xy[1], BIN_WALL_HEIGHT / 2.0],
        half_extents: [BIN_INNER_HALF, BIN_INNER_HALF, BIN_WALL_HEIGHT / 2.0],
    };
    (vec![cube, bin], goal)
}

/// Half thickness of the wall (along x).
pub const WALL_HALF_THICKNESS: f64 = 0.01;

fn sample_reach_around_wall(rng: &mut ChaCha8Rng) -> (Vec<SceneObject>, TaskGoal) {
    // A wall too tall for the forearm to pass over stands between the robot and the
    // target: the arm has to reach around its left or right end.
    let wall_x = rng.random_range(0.40..0.44);
    let wall_y = rng.random_range(-0.02..0.02);
    let half_width = rng.random_range(0.08..0.10);
    let height = rng.random_range(WALL_MIN_HEIGHT..WALL_MIN_HEIGHT + 0.05);
    let target = Vector3::new(
        wall_x + rng.random_range(0.11..0.14),
        wall_y + rng.random_range(-0.03..0.03),
        rng.random_range(0.12..0.2),
    );
    let wall = SceneObject {
        name: "wall".into(),
        pose: Isometry3::translation(wall_x, wall_y, height / 2.0),
        parts: single(
            Shape::Cuboid { half_extents: [WALL_HALF_THICKNESS, half_width, height / 2.0] },
            colours::WALL,
        ),
        dynamics: Dynamics::Static,
        grasp: None,
    };
    let target = SceneObject {
        name: "target".into(),
        pose: Isometry3::translation(target.x, target.y, target.z),
        parts: single(Shape::Sphere { radius: TARGET_RADIUS }, colours::RED),
        dynamics: Dynamics::Marker,
        grasp: None,
    };
    (vec![target, wall], TaskGoal::Touch { object: 0, radius: TOUCH_RADIUS })
}

/// The lowest wall of reach_around_wall (metres).
pub const WALL_MIN_HEIGHT: f64 = 0.5;

/// How far the drawer must be pulled out.
pub const DRAWER_OPEN_DISTANCE: f64 = 0.12;
/// Height of the drawer handle's centre above the table.
pub const HANDLE_HEIGHT: f64 = 0.10;
/// How far the handle bar's centre stands out of the drawer front (room for a finger
/// between bar and front).
pub const HANDLE_STANDOFF: f64 = 0.06;
/// Drawer travel limit.
pub const DRAWER_TRAVEL: f64 = 0.16;
/// Height of the cabinet's top face: 3 cm above the handle, so a top-down hand clears it.
pub const CABINET_HEIGHT: f64 = HANDLE_HEIGHT + 0.03;

fn sample_open_drawer(rng: &mut ChaCha8Rng) -> (Vec<SceneObject>, TaskGoal) {
    // Cabinet frame: origin at the bottom centre of the front face, x = outward front
    // normal (towards the robot, turned by up to 25 deg), z up.
    let front_x = rng.random_range(0.6..0.66);
    let front_y = rng.random_range(-0.12..0.12);
    let turn = PI + rng.random_range(-25f64..25.0).to_radians();
    let frame = Isometry3::from_parts(Translation3::new(front_x, front_y, 0.0), yaw(turn));
    let h = CABINET_HEIGHT / 2.0;
    let cabinet = SceneObject {
        name: "cabinet".into(),
        pose: frame,
        parts: vec![Part {
            shape: Shape::Cuboid { half_extents: [0.08, 0.15, h] },
            local: Isometry3::translation(-0.08, 0.0, h),
            colour: colours::CABINET,
        }],
        dynamics: Dynamics::Static,
        grasp: None,
    };
    let normal = frame.rotation * Vector3::x();
    let drawer_pose = frame * Isometry3::translation(0.0, 0.0, HANDLE_HEIGHT);
    let drawer = SceneObject {
        name: "drawer".into(),
        pose: drawer_pose,
        parts: vec![
            Part {
                shape: Shape::Cuboid { half_extents: [0.075, 0.13, 0.025] },
                local: Isometry3::translation(-0.073, 0.0, 0.0),
                colour: colours::DRAWER,
            },
            // A horizontal bar on two standoffs, grasped from above.
            Part {
                shape: Shape::Cuboid { half_extents: [0.008, 0.06, 0.008] },
                local: Isometry3::translation(HANDLE_STANDOFF, 0.0, 0.0),
                colour: colours::HANDLE,
            },
            Part {
                shape: Shape::Cuboid { half_extents: [HANDLE_STANDOFF / 2.0, 0.006, 0.006] },
                local: Isometry3::translation(HANDLE_STANDOFF / 2.0, 0.054, 0.0),
                colour: colours::HANDLE,
            },
            Part {
                shape: Shape::Cuboid { half_extents: [HANDLE_STANDOFF / 2.0, 0.006, 0.006] },
                local: Isometry3::translation(HANDLE_STANDOFF / 2.0, -0.054, 0.0),
                colour: colours::HANDLE,
            },
        ],
        dynamics: Dynamics::Prismatic {
            axis: [normal.x, normal.y, normal.z],
            lower: 0.0,
            upper: DRAWER_TRAVEL,
            mass: 0.5,
            damping: 3.0,
            stiffness: 0.0,
        },
        grasp: Some(GraspRegion {
            local: Isometry3::translation(HANDLE_STANDOFF, 0.0, 0.0),
            half_extents: [0.01, 0.04, 0.012],
            width: 0.016,
            closing_axis: None,
        }),
    };
    (vec![cabinet, drawer], TaskGoal::Displace { object: 1, distance: DRAWER_OPEN_DISTANCE })
}

/// The world centre of an object (its pose's translation) as a point.
pub fn centre(object: &SceneObject) -> Point3<f64> {
    Point3::from(object.pose.translation.vector)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_parse_both_ways() {
        for t in Task::ALL {
            assert_eq!(t.code().parse::<Task>().unwrap(), t);
            assert_eq!(t.name().parse::<Task>().unwrap(), t);
        }
        assert!("XX".parse::<Task>().is_err());
    }

    #[test]
    fn same_seed_same_objects_bit_for_bit() {
        for t in Task::ALL {
            let (a, ga) = t.sample_objects(42);
            let (b, gb) = t.sample_objects(42);
            assert_eq!(serde_json::to_string(&a).unwrap(), serde_json::to_string(&b).unwrap());
            assert_eq!(ga, gb);
            let (c, _) = t.sample_objects(43);
            assert_ne!(serde_json::to_string(&a).unwrap(), serde_json::to_string(&c).unwrap());
        }
    }

    #[test]
    fn reach_targets_are_separated_and_in_the_workspace() {
        for seed in 0..50 {
            let (objects, _) = Task::RT.sample_objects(seed);
            assert_eq!(objects.len(), 3);
            for (i, a) in objects.iter().enumerate() {
                let p = a.pose.translation.vector;
                assert!(p.z > TARGET_RADIUS && p.x > 0.3 && p.x < 0.65 && p.y.abs() < 0.3);
                for b in &objects[i + 1..] {
                    assert!((p - b.pose.translation.vector).norm() >= 0.12);
                }
            }
            assert_eq!(objects[0].parts[0].colour, colours::RED);
            assert!(objects[1..].iter().all(|o| o.parts[0].colour != colours::RED));
        }
    }

    #[test]
    fn goals_evaluate_their_conditions() {
        let start = vec![Isometry3::translation(0.5, 0.0, 0.05)];
        let mut state = WorldState {
            tcp: Isometry3::translation(0.5, 0.0, 0.08),
            object_poses: start.clone(),
            start_poses: start,
            joint_position: vec![0.0],
            at_rest: vec![true],
            grasped: None,
        };
        assert!(TaskGoal::Touch { object: 0, radius: 0.035 }.is_met(&state));
        assert!(!TaskGoal::Touch { object: 0, radius: 0.02 }.is_met(&state));
        assert!(!TaskGoal::Lift { object: 0, height: 0.1 }.is_met(&state));
        state.object_poses[0] = Isometry3::translation(0.5, 0.0, 0.16);
        assert!(TaskGoal::Lift { object: 0, height: 0.1 }.is_met(&state));
        state.joint_position[0] = 0.009;
        assert!(TaskGoal::Displace { object: 0, distance: 0.008 }.is_met(&state));
        let region =
            TaskGoal::InRegion { object: 0, centre: [0.5, 0.0, 0.15], half_extents: [0.05; 3] };
        assert!(region.is_met(&state));
        state.grasped = Some(0);
        assert!(!region.is_met(&state));
    }
}
