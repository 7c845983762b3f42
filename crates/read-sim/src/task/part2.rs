//! The scene samplers of the benchmark's second six tasks (SB, SL, CB, TT, PK, IP): placing
//! precision, pushing, articulated arcs, rotation along the motion, grasp yaw and
//! millimetre insertion.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::f64::consts::{FRAC_PI_2, PI};

use super::{Support, TaskGoal, colours, single, yaw};
use crate::scene::{Dynamics, GraspRegion, Part, SceneObject, Shape};

/// Half edge of the red block of stack_blocks (and of its distractors).
pub const BLOCK_HALF: f64 = 0.02;
/// Half edge of the green block it is stacked on (wider, so a stack stands).
pub const BASE_BLOCK_HALF: f64 = 0.025;

/// A cube on the table that the gripper can hold from any side.
fn block(
    name: &str,
    xy: [f64; 2],
    half: f64,
    turn: f64,
    colour: [f32; 3],
    mass: f64,
) -> SceneObject {
    SceneObject {
        name: name.into(),
        pose: Isometry3::from_parts(Translation3::new(xy[0], xy[1], half), yaw(turn)),
        parts: single(Shape::Cuboid { half_extents: [half; 3] }, colour),
        dynamics: Dynamics::Dynamic { mass, friction: 0.8 },
        grasp: Some(GraspRegion {
            local: Isometry3::identity(),
            half_extents: [0.012, 0.012, half - 0.002],
            width: 2.0 * half,
            closing_axis: None,
        }),
    }
}

/// Samples `count` table positions in a box, at least `gap` apart (rejection sampling with
/// a fixed number of tries per point, then the best of them, so it always terminates).
fn spread(
    rng: &mut ChaCha8Rng,
    count: usize,
    x: (f64, f64),
    y: (f64, f64),
    gap: f64,
) -> Vec<[f64; 2]> {
    let mut points: Vec<[f64; 2]> = Vec::new();
    while points.len() < count {
        let mut best = [0.0; 2];
        let mut best_clearance = f64::NEG_INFINITY;
        for _ in 0..64 {
            let p = [rng.random_range(x.0..x.1), rng.random_range(y.0..y.1)];
            let clearance = points
                .iter()
                .map(|q| ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt())
                .fold(f64::INFINITY, f64::min);
            if clearance >= gap {
                best = p;
                break;
            }
            if clearance > best_clearance {
                best_clearance = clearance;
                best = p;
            }
        }
        points.push(best);
    }
    points
}

pub(super) fn sample_stack_blocks(rng: &mut ChaCha8Rng) -> (Vec<SceneObject>, TaskGoal) {
    let distractors = rng.random_range(1..=2);
    let spots = spread(rng, 2 + distractors, (0.36, 0.62), (-0.24, 0.24), 0.1);
    let mut palette =
        vec![colours::BLUE, colours::OTHERS[2], colours::OTHERS[3], colours::OTHERS[4]];
    let mut objects = vec![
        block("red block", spots[0], BLOCK_HALF, rng.random_range(-PI..PI), colours::RED, 0.1),
        block(
            "green block",
            spots[1],
            BASE_BLOCK_HALF,
            rng.random_range(-PI..PI),
            colours::GREEN,
            0.3,
        ),
    ];
    for (i, spot) in spots[2..].iter().enumerate() {
        let colour = palette.remove(rng.random_range(0..palette.len()));
        let turn = rng.random_range(-PI..PI);
        objects.push(block(&format!("distractor{}", i + 1), *spot, BLOCK_HALF, turn, colour, 0.1));
    }
    let support = Support {
        object: 1,
        half_extents: [BASE_BLOCK_HALF; 3],
        reach: 0.0,
        height: BLOCK_HALF + 0.01,
    };
    (objects, TaskGoal::RestsOn { object: 0, support })
}

/// Half edge of the block of slide_block.
pub const SLIDE_BLOCK_HALF: f64 = 0.025;
/// Half side of the target square it must end in (its centre must lie over the square).
pub const SLIDE_TARGET_HALF: f64 = 0.03;

pub(super) fn sample_slide_block(rng: &mut ChaCha8Rng) -> (Vec<SceneObject>, TaskGoal) {
    // The block and the square 13-22 cm apart in any direction the arm can push along.
    let (block_xy, target_xy) = loop {
        let b = [rng.random_range(0.36..0.6), rng.random_range(-0.22..0.22)];
        let dir = rng.random_range(-PI..PI);
        let dist = rng.random_range(0.13..0.22);
        let t = [b[0] + dist * dir.cos(), b[1] + dist * dir.sin()];
        if (0.34..0.64).contains(&t[0]) && t[1].abs() < 0.26 {
            break (b, t);
        }
    };
    let block = SceneObject {
        name: "block".into(),
        pose: Isometry3::from_parts(
            Translation3::new(block_xy[0], block_xy[1], SLIDE_BLOCK_HALF),
            yaw(rng.random_range(-PI..PI)),
        ),
        parts: single(Shape::Cuboid { half_extents: [SLIDE_BLOCK_HALF; 3] }, colours::RED),
        dynamics: Dynamics::Dynamic { mass: 0.2, friction: 0.5 },
        grasp: None,
    };
    let target = SceneObject {
        name: "target square".into(),
        pose: Isometry3::from_parts(
            Translation3::new(target_xy[0], target_xy[1], 0.001),
            yaw(rng.random_range(-FRAC_PI_2..FRAC_PI_2)),
        ),
        parts: single(
            Shape::Cuboid { half_extents: [SLIDE_TARGET_HALF, SLIDE_TARGET_HALF, 0.001] },
            colours::GREEN,
        ),
        dynamics: Dynamics::Marker,
        grasp: None,
    };
    let support = Support {
        object: 1,
        half_extents: [SLIDE_TARGET_HALF, SLIDE_TARGET_HALF, 0.001],
        reach: 0.0,
        height: SLIDE_BLOCK_HALF + 0.01,
    };
    (vec![block, target], TaskGoal::RestsOn { object: 0, support })
}

/// Height of the box of close_box (its walls' top).
pub const BOX_HEIGHT: f64 = 0.08;
/// Half depth of the box (along the lid's length, from hinge to free edge).
pub const BOX_HALF_DEPTH: f64 = 0.06;
/// Half width of the box (along the hinge).
pub const BOX_HALF_WIDTH: f64 = 0.06;
/// Half thickness of the lid.
pub const LID_HALF_THICKNESS: f64 = 0.005;
/// The lid counts as shut within this angle of closed.
pub const LID_SHUT_ANGLE: f64 = 10.0 * PI / 180.0;

pub(super) fn sample_close_box(rng: &mut ChaCha8Rng) -> (Vec<SceneObject>, TaskGoal) {
    // Box frame: origin at the bottom centre, x towards the robot (turned by up to 50 deg),
    // z up. The hinge runs along the top of the wall nearest the robot, so the open lid
    // stands between the box and the robot and is pushed away over the box.
    let centre = [rng.random_range(0.44..0.58), rng.random_range(-0.22..0.22)];
    let turn = PI + rng.random_range(-50f64..50.0).to_radians();
    let frame = Isometry3::from_parts(Translation3::new(centre[0], centre[1], 0.0), yaw(turn));
    let (hx, hy, h, t) = (BOX_HALF_DEPTH, BOX_HALF_WIDTH, BOX_HEIGHT / 2.0, 0.005);
    let wall = |x: f64, y: f64, z: f64, half: [f64; 3]| Part {
        shape: Shape::Cuboid { half_extents: half },
        local: Isometry3::translation(x, y, z),
        colour: colours::BOX,
    };
    let body = SceneObject {
        name: "box".into(),
        pose: frame,
        parts: vec![
            wall(0.0, 0.0, t, [hx, hy, t]),
            wall(hx - t, 0.0, h, [t, hy, h]),
            wall(-hx + t, 0.0, h, [t, hy, h]),
            wall(0.0, hy - t, h, [hx, t, h]),
            wall(0.0, -hy + t, h, [hx, t, h]),
        ],
        dynamics: Dynamics::Static,
        grasp: None,
    };
    // The closed lid lies on the walls; it opens about box +y through the hinge by `open`.
    let open = rng.random_range(65f64..95.0).to_radians();
    let hinge_local = Point3::new(hx, 0.0, BOX_HEIGHT);
    let hinge = frame * hinge_local;
    let axis = frame.rotation * Vector3::y();
    let closed = frame * Isometry3::translation(0.0, 0.0, BOX_HEIGHT + LID_HALF_THICKNESS);
    let opening = Isometry3::rotation_wrt_point(
        UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(axis), open),
        hinge,
    );
    let lid = SceneObject {
        name: "lid".into(),
        pose: opening * closed,
        parts: single(Shape::Cuboid { half_extents: [hx, hy, LID_HALF_THICKNESS] }, colours::LID),
        // Closing turns the lid about -axis; the joint stops where the lid rests on the walls.
        dynamics: Dynamics::Revolute {
            hinge: [hinge.x, hinge.y, hinge.z],
            axis: [-axis.x, -axis.y, -axis.z],
            lower: -0.15,
            upper: open,
            mass: 0.2,
            damping: 0.2,
            stiffness: 0.0,
        },
        grasp: None,
    };
    (vec![body, lid], TaskGoal::Displace { object: 1, distance: open - LID_SHUT_ANGLE })
}

/// How far the tap's lever must turn (either way).
pub const TAP_TURN: f64 = 80.0 * PI / 180.0;
/// Half side of the tap's body.
pub const TAP_HALF_SIDE: f64 = 0.025;
/// Half length of the lever: a bar across the tap's axis, like a two-armed tap handle.
pub const LEVER_HALF_LENGTH: f64 = 0.08;
/// Half thickness of the lever bar.
pub const LEVER_HALF: f64 = 0.01;
/// Half length (along the bar) of the lever's grasp region, centred on the tap's axis.
pub const LEVER_GRASP_HALF: f64 = 0.012;

pub(super) fn sample_turn_tap(rng: &mut ChaCha8Rng) -> (Vec<SceneObject>, TaskGoal) {
    let x = rng.random_range(0.42..0.56);
    let y = rng.random_range(-0.16..0.16);
    let height = rng.random_range(0.1..0.15);
    let tap = SceneObject {
        name: "tap".into(),
        pose: Isometry3::from_parts(
            Translation3::new(x, y, height / 2.0),
            yaw(rng.random_range(-FRAC_PI_2..FRAC_PI_2)),
        ),
        // A square pillar: parry's cylinder-box queries report contact millimetres early,
        // which the fingers passing over the tap would count as a collision.
        parts: single(
            Shape::Cuboid { half_extents: [TAP_HALF_SIDE, TAP_HALF_SIDE, height / 2.0] },
            colours::GREY,
        ),
        dynamics: Dynamics::Static,
        grasp: None,
    };
    // The lever's frame: on the tap's axis at the bar's height, local x along the bar. It is
    // held at the axis, so only turning the hand turns it: moving the hand does not.
    let lever_z = height + LEVER_HALF + 0.004;
    let heading = rng.random_range(-FRAC_PI_2..FRAC_PI_2);
    let lever = SceneObject {
        name: "lever".into(),
        pose: Isometry3::from_parts(Translation3::new(x, y, lever_z), yaw(heading)),
        parts: vec![
            Part {
                shape: Shape::Cuboid { half_extents: [LEVER_HALF_LENGTH, LEVER_HALF, LEVER_HALF] },
                local: Isometry3::identity(),
                colour: colours::RED,
            },
            // Light caps on the bar's ends show its heading from any side.
            Part {
                shape: Shape::Cuboid {
                    half_extents: [0.01, LEVER_HALF + 0.001, LEVER_HALF + 0.001],
                },
                local: Isometry3::translation(LEVER_HALF_LENGTH - 0.01, 0.0, 0.0),
                colour: colours::LEVER,
            },
            Part {
                shape: Shape::Cuboid {
                    half_extents: [0.01, LEVER_HALF + 0.001, LEVER_HALF + 0.001],
                },
                local: Isometry3::translation(-LEVER_HALF_LENGTH + 0.01, 0.0, 0.0),
                colour: colours::LEVER,
            },
        ],
        dynamics: Dynamics::Revolute {
            hinge: [x, y, lever_z],
            axis: [0.0, 0.0, 1.0],
            lower: -100f64.to_radians(),
            upper: 100f64.to_radians(),
            mass: 0.1,
            damping: 0.05,
            stiffness: 0.0,
        },
        grasp: Some(GraspRegion {
            local: Isometry3::identity(),
            half_extents: [LEVER_GRASP_HALF, 0.006, 0.01],
            width: 2.0 * LEVER_HALF,
            closing_axis: Some([0.0, 1.0, 0.0]),
        }),
    };
    (vec![tap, lever], TaskGoal::Turn { object: 1, angle: TAP_TURN })
}

/// Half length of the knife.
pub const KNIFE_HALF_LENGTH: f64 = 0.1;
/// Half width of the knife (across its axis: what the fingers close on).
pub const KNIFE_HALF_WIDTH: f64 = 0.012;
/// Half thickness of the knife.
pub const KNIFE_HALF_THICKNESS: f64 = 0.008;
/// Half extents of the board: 24 cm long, 7 cm wide, 1.2 cm thick.
pub const BOARD_HALF_EXTENTS: [f64; 3] = [0.12, 0.035, 0.006];
/// How much of the knife (from its centre, either way) must lie over the board.
pub const KNIFE_REACH: f64 = 0.09;

pub(super) fn sample_put_knife_on_board(rng: &mut ChaCha8Rng) -> (Vec<SceneObject>, TaskGoal) {
    // Knife and board on opposite sides, far enough apart that neither overlaps the other.
    let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
    let (knife_xy, board_xy) = loop {
        let k: [f64; 2] = [rng.random_range(0.38..0.58), side * rng.random_range(0.06..0.22)];
        let b: [f64; 2] = [rng.random_range(0.42..0.58), -side * rng.random_range(0.1..0.2)];
        if ((k[0] - b[0]).powi(2) + (k[1] - b[1]).powi(2)).sqrt() >= 0.27 {
            break (k, b);
        }
    };
    let (hl, hw, ht) = (KNIFE_HALF_LENGTH, KNIFE_HALF_WIDTH, KNIFE_HALF_THICKNESS);
    let knife = SceneObject {
        name: "knife".into(),
        pose: Isometry3::from_parts(
            Translation3::new(knife_xy[0], knife_xy[1], ht),
            yaw(rng.random_range(-FRAC_PI_2..FRAC_PI_2)),
        ),
        // A light blade and a dark handle of one bar's section.
        parts: vec![
            Part {
                shape: Shape::Cuboid { half_extents: [0.055, hw, ht] },
                local: Isometry3::translation(hl - 0.055, 0.0, 0.0),
                colour: colours::BLADE,
            },
            Part {
                shape: Shape::Cuboid { half_extents: [0.045, hw, ht] },
                local: Isometry3::translation(-hl + 0.045, 0.0, 0.0),
                colour: colours::HANDLE,
            },
        ],
        dynamics: Dynamics::Dynamic { mass: 0.1, friction: 0.8 },
        grasp: Some(GraspRegion {
            local: Isometry3::identity(),
            half_extents: [0.03, 0.006, ht - 0.002],
            width: 2.0 * hw,
            closing_axis: Some([0.0, 1.0, 0.0]),
        }),
    };
    let board = SceneObject {
        name: "board".into(),
        pose: Isometry3::from_parts(
            Translation3::new(board_xy[0], board_xy[1], BOARD_HALF_EXTENTS[2]),
            yaw(rng.random_range(-FRAC_PI_2..FRAC_PI_2)),
        ),
        parts: single(Shape::Cuboid { half_extents: BOARD_HALF_EXTENTS }, colours::BOARD),
        dynamics: Dynamics::Static,
        grasp: None,
    };
    let support = Support {
        object: 1,
        half_extents: BOARD_HALF_EXTENTS,
        reach: KNIFE_REACH,
        height: ht + 0.01,
    };
    (vec![knife, board], TaskGoal::RestsOn { object: 0, support })
}

/// Half side of the square peg.
pub const PEG_HALF_SIDE: f64 = 0.012;
/// Half length of the peg.
pub const PEG_HALF_LENGTH: f64 = 0.045;
/// Clearance between each of the peg's faces and the hole's walls (so a centred peg may
/// be turned by at most about 9 deg from the hole's sides).
pub const PEG_CLEARANCE: f64 = 0.002;
/// Depth of the hole (the block's height; the table is its floor).
pub const HOLE_DEPTH: f64 = 0.04;
/// How deep the peg's bottom must be below the block's top face.
pub const INSERT_DEPTH: f64 = 0.03;
/// Half side of the block the hole is cut into.
pub const HOLE_BLOCK_HALF: f64 = 0.055;

pub(super) fn sample_insert_peg(rng: &mut ChaCha8Rng) -> (Vec<SceneObject>, TaskGoal) {
    let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
    let peg_xy = [rng.random_range(0.38..0.58), side * rng.random_range(0.06..0.2)];
    let hole_xy = [rng.random_range(0.42..0.58), -side * rng.random_range(0.08..0.2)];
    // The peg stands square to the hole: at 64 x 64 the peg is under two pixels wide, so
    // its own yaw could not be read from the image, while the hole block's can.
    let turn = rng.random_range(-FRAC_PI_2..FRAC_PI_2);
    let peg = SceneObject {
        name: "peg".into(),
        pose: Isometry3::from_parts(
            Translation3::new(peg_xy[0], peg_xy[1], PEG_HALF_LENGTH),
            yaw(turn),
        ),
        // Square, like RLBench's peg: a flat-ended cylinder in parry catches on the rim of
        // a hole even when centred, and a rounded one centres itself from a centimetre off.
        parts: single(
            Shape::Cuboid { half_extents: [PEG_HALF_SIDE, PEG_HALF_SIDE, PEG_HALF_LENGTH] },
            colours::RED,
        ),
        dynamics: Dynamics::Dynamic { mass: 0.05, friction: 0.6 },
        grasp: Some(GraspRegion {
            local: Isometry3::translation(0.0, 0.0, PEG_HALF_LENGTH - 0.02),
            half_extents: [0.005, 0.005, 0.012],
            width: 2.0 * PEG_HALF_SIDE,
            closing_axis: None,
        }),
    };
    // A square hole of the peg's half side + clearance through a block, of four walls.
    let (outer, inner, h) = (HOLE_BLOCK_HALF, PEG_HALF_SIDE + PEG_CLEARANCE, HOLE_DEPTH / 2.0);
    let rim = (outer - inner) / 2.0;
    let wall = |x: f64, y: f64, half: [f64; 3]| Part {
        shape: Shape::Cuboid { half_extents: half },
        local: Isometry3::translation(x, y, 0.0),
        colour: colours::HOLE_BLOCK,
    };
    let block = SceneObject {
        name: "hole block".into(),
        pose: Isometry3::from_parts(Translation3::new(hole_xy[0], hole_xy[1], h), yaw(turn)),
        parts: vec![
            wall(0.0, inner + rim, [outer, rim, h]),
            wall(0.0, -inner - rim, [outer, rim, h]),
            wall(inner + rim, 0.0, [rim, inner, h]),
            wall(-inner - rim, 0.0, [rim, inner, h]),
        ],
        dynamics: Dynamics::Static,
        grasp: None,
    };
    // Inserted: the peg's axis where the hole's walls let it be (within the clearance of the
    // hole's axis along the hole's sides, so within a world-axis box of sqrt 2 times that,
    // plus half a millimetre, at any yaw) and its bottom at least INSERT_DEPTH below the
    // top face, released.
    let lateral = PEG_CLEARANCE * std::f64::consts::SQRT_2 + 0.0005;
    let top_centre = HOLE_DEPTH - INSERT_DEPTH + PEG_HALF_LENGTH;
    let goal = TaskGoal::InRegion {
        object: 0,
        centre: [hole_xy[0], hole_xy[1], (PEG_HALF_LENGTH - 0.005 + top_centre) / 2.0],
        half_extents: [lateral, lateral, (top_centre - PEG_HALF_LENGTH + 0.005) / 2.0],
    };
    (vec![peg, block], goal)
}
