//! The scripted experts of the benchmark's second six tasks (SB, SL, CB, TT, PK, IP).

use nalgebra::{Point3, Rotation3, Unit, UnitQuaternion, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use read_motion::{GRIP_CLOSED, GRIP_OPEN};
use std::f64::consts::{FRAC_PI_2, PI};

use super::{Waypoint, down, jitter, start_pose};
use crate::error::SimError;
use crate::robot::{FINGER_HALF_EXTENTS, IkConfig, Panda, Q_MAX, Q_MIN, wrap_angle};
use crate::scene::{Dynamics, Scene, SceneObject};
use crate::task::{
    BASE_BLOCK_HALF, BLOCK_HALF, BOARD_HALF_EXTENTS, HOLE_DEPTH, KNIFE_HALF_THICKNESS,
    LEVER_GRASP_HALF, LID_HALF_THICKNESS, PEG_HALF_LENGTH, SLIDE_BLOCK_HALF, Task,
};

/// How far the fingertips reach past the TCP along the hand's z axis.
const FINGERTIP_PAST_TCP: f64 = 0.005;
/// Height of a finger box above its tip.
const FINGER_LENGTH: f64 = 2.0 * 0.025;

fn wp(position: Point3<f64>, rotation: Rotation3<f64>, grip: f64, duration: f64) -> Waypoint {
    Waypoint { position, rotation, grip, duration }
}

/// The first four waypoints of a pick: above the grasp (8-12 cm, drawn), down to it, close,
/// and lift to `carry` height, with the standard jitter of each segment.
fn pick(
    rng: &mut ChaCha8Rng,
    grasp: Point3<f64>,
    rotation: Rotation3<f64>,
    carry: f64,
    lift_duration: f64,
) -> [Waypoint; 4] {
    [
        wp(
            grasp + Vector3::new(0.0, 0.0, rng.random_range(0.08..0.12)),
            rotation,
            GRIP_OPEN,
            jitter(rng, 2.5),
        ),
        wp(grasp, rotation, GRIP_OPEN, jitter(rng, 1.2)),
        wp(grasp, rotation, GRIP_CLOSED, jitter(rng, 0.7)),
        wp(Point3::new(grasp.x, grasp.y, carry), rotation, GRIP_CLOSED, jitter(rng, lift_duration)),
    ]
}

/// An angle folded into (-pi/2, pi/2] (a direction without sign).
fn fold_half_turn(a: f64) -> f64 {
    let a = wrap_angle(a);
    if a > FRAC_PI_2 {
        a - PI
    } else if a <= -FRAC_PI_2 {
        a + PI
    } else {
        a
    }
}

/// The yaw (about world z, from the start posture, folded to (-pi/2, pi/2]) that makes the
/// top-down fingers close along the horizontal world direction `closing`.
fn closing_yaw(scene: &Scene, closing: &Vector3<f64>) -> f64 {
    let y0 = start_pose(scene).rotation * Vector3::y();
    fold_half_turn(closing.y.atan2(closing.x) - y0.y.atan2(y0.x))
}

/// A top-down grasp yaw on two opposite faces of a box turned by `rotation`: the face pair
/// chosen at random, both within a quarter turn of the start posture.
fn face_grasp_yaw(scene: &Scene, rotation: &UnitQuaternion<f64>, rng: &mut ChaCha8Rng) -> f64 {
    let base = closing_yaw(scene, &(rotation * Vector3::x()));
    let other = if base > 0.0 { base - FRAC_PI_2 } else { base + FRAC_PI_2 };
    if rng.random_bool(0.5) { base } else { other }
}

/// How far (radians) inside its limits joint 7 must stay at a planned hand yaw: at the
/// limit the IK can only follow a turning hand by swinging the other joints, too fast.
const WRIST_MARGIN: f64 = 0.3;

/// Whether the top-down hand turned by `yaw` at `position` is reachable with joint 7 at
/// least [`WRIST_MARGIN`] inside its limits (joint 7's angle for a top-down hand is fixed
/// by the yaw and joint 1, so one IK solve from the start posture tells).
fn wrist_fits(scene: &Scene, position: &Point3<f64>, yaw: f64) -> bool {
    let target = nalgebra::Isometry3::from_parts(
        nalgebra::Translation3::from(position.coords),
        UnitQuaternion::from_rotation_matrix(&down(scene, yaw)),
    );
    let sol = Panda.inverse(&target, &scene.start_joints, &IkConfig::standard());
    let q7 = sol.joints[6];
    sol.within(0.005, 0.05) && q7 > Q_MIN[6] + WRIST_MARGIN && q7 < Q_MAX[6] - WRIST_MARGIN
}

/// Whether the wrist stays in range (see [`wrist_fits`]) along a straight move from
/// `from` to `to` while the hand turns from yaw `a` to yaw `b` (checked at five points).
fn turn_fits(scene: &Scene, from: &Point3<f64>, a: f64, to: &Point3<f64>, b: f64) -> bool {
    (0..=4).map(|k| k as f64 / 4.0).all(|f| wrist_fits(scene, &from.lerp(to, f), a + (b - a) * f))
}

/// The angle among `base + k * period` (k = -4..=4) nearest `near`.
fn nearest_equivalent(base: f64, period: f64, near: f64) -> f64 {
    (-4..=4)
        .map(|k| base + k as f64 * period)
        .min_by(|a, b| (a - near).abs().total_cmp(&(b - near).abs()))
        .unwrap_or(base)
}

/// The largest turn (radians) of the hand while carrying the knife.
const MAX_CARRY_TURN: f64 = 2.6;

fn noise3(rng: &mut ChaCha8Rng, xy: f64, z: f64) -> Vector3<f64> {
    Vector3::new(rng.random_range(-xy..xy), rng.random_range(-xy..xy), rng.random_range(-z..z))
}

/// The waypoints of one randomised attempt at a part-2 task, and its homotopy's name.
pub(super) fn propose(
    scene: &Scene,
    rng: &mut ChaCha8Rng,
) -> Result<(Vec<Waypoint>, &'static str), SimError> {
    let fail = |reason: &str| SimError::ExpertFailed {
        task: scene.task.code(),
        seed: scene.seed,
        reason: reason.into(),
    };
    let object = |name: &str| -> Result<&SceneObject, SimError> {
        let i = scene.object_index(name).ok_or_else(|| fail(&format!("no object `{name}`")))?;
        Ok(&scene.objects[i])
    };
    let centre = |o: &SceneObject| Point3::from(o.pose.translation.vector);
    match scene.task {
        Task::SB => {
            let red = object("red block")?;
            let green = object("green block")?;
            let grasp = centre(red) + Vector3::new(0.0, 0.0, rng.random_range(-0.003..0.004));
            let top = centre(green).z + BASE_BLOCK_HALF;
            let place_centre = Point3::new(
                green.pose.translation.x + rng.random_range(-0.004..0.004),
                green.pose.translation.y + rng.random_range(-0.004..0.004),
                top + BLOCK_HALF + rng.random_range(0.003..0.008),
            );
            // Either pair of the red block's faces; the red block is set down square on the
            // green one, the hand turning by at most 45 deg, and both yaws in the wrist's
            // range.
            let first = face_grasp_yaw(scene, &red.pose.rotation, rng);
            let second = if first > 0.0 { first - FRAC_PI_2 } else { first + FRAC_PI_2 };
            let green_faces = closing_yaw(scene, &(green.pose.rotation * Vector3::x()));
            let (grasp_noise, place_noise) =
                (rng.random_range(-0.06..0.06), rng.random_range(-0.1..0.1));
            let place = place_centre + (grasp - centre(red));
            let carry = rng.random_range(0.16..0.22);
            let (yaw_grasp, yaw_place) = [first, second]
                .into_iter()
                .map(|g| {
                    let g = g + grasp_noise;
                    (g, nearest_equivalent(green_faces, FRAC_PI_2, g) + place_noise)
                })
                .find(|(g, p)| {
                    wrist_fits(scene, &grasp, *g)
                        && turn_fits(
                            scene,
                            &Point3::new(grasp.x, grasp.y, carry),
                            *g,
                            &Point3::new(place.x, place.y, carry),
                            *p,
                        )
                        && wrist_fits(scene, &place, *p)
                })
                .ok_or_else(|| fail("no grasp keeps the wrist within its range"))?;
            let r_grasp = down(scene, yaw_grasp);
            let r_place = down(scene, yaw_place);
            let over = Point3::new(place.x, place.y, carry);
            Ok((
                [
                    &pick(rng, grasp, r_grasp, carry, 1.5)[..],
                    &[
                        wp(over, r_place, GRIP_CLOSED, jitter(rng, 2.0)),
                        wp(place, r_place, GRIP_CLOSED, jitter(rng, 1.3)),
                        wp(place, r_place, GRIP_OPEN, jitter(rng, 0.6)),
                        wp(
                            place + Vector3::new(0.0, 0.0, 0.08),
                            r_place,
                            GRIP_OPEN,
                            jitter(rng, 0.8),
                        ),
                    ],
                ]
                .concat(),
                "",
            ))
        }
        Task::SL => {
            let block = centre(object("block")?);
            let target = centre(object("target square")?);
            let along = Vector3::new(target.x - block.x, target.y - block.y, 0.0).normalize();
            let across = Vector3::new(-along.y, along.x, 0.0);
            // The closed fingers push with their flat side: the hand's x axis along the push.
            let r = down(scene, closing_yaw(scene, &across) + rng.random_range(-0.1..0.1));
            let gap = SLIDE_BLOCK_HALF + FINGER_HALF_EXTENTS[0];
            let z = rng.random_range(0.018..0.026);
            let behind = block - along * (gap + rng.random_range(0.03..0.05));
            let behind = Point3::new(behind.x, behind.y, z);
            let end = target - along * (gap + rng.random_range(-0.008..0.008))
                + across * rng.random_range(-0.004..0.004);
            let end = Point3::new(end.x, end.y, z);
            Ok((
                vec![
                    wp(
                        behind + Vector3::new(0.0, 0.0, rng.random_range(0.08..0.12)),
                        r,
                        GRIP_CLOSED,
                        jitter(rng, 3.0),
                    ),
                    wp(behind, r, GRIP_CLOSED, jitter(rng, 1.5)),
                    wp(end, r, GRIP_CLOSED, jitter(rng, 3.0)),
                    wp(end, r, GRIP_CLOSED, jitter(rng, 0.5)),
                    wp(end + Vector3::new(0.0, 0.0, 0.08), r, GRIP_CLOSED, jitter(rng, 1.0)),
                ],
                "",
            ))
        }
        Task::CB => {
            let frame = object("box")?.pose;
            let lid = object("lid")?;
            let Dynamics::Revolute { hinge, upper: open, .. } = lid.dynamics else {
                return Err(fail("the lid is not on a revolute joint"));
            };
            let hinge = Point3::from(Vector3::from(hinge));
            let side = frame.rotation * Vector3::y();
            let towards_robot = frame.rotation * Vector3::x();
            let turn = |phi: f64| UnitQuaternion::from_axis_angle(&Unit::new_normalize(side), phi);
            let reach = rng.random_range(0.55..0.85) * 2.0 * crate::task::BOX_HALF_DEPTH;
            let press = rng.random_range(0.002..0.004);
            // The TCP that puts the fingers against the lid's outer face, `reach` from the
            // hinge, with the lid open by `phi`: the contact point plus the finger box's
            // extent towards the lid (its side, tip or top, depending on the lid's slope).
            let tcp_at = |phi: f64| {
                let u = turn(phi) * -towards_robot;
                let n = turn(phi) * Vector3::z();
                let (dx, dz) = (phi.sin(), phi.cos());
                let extent = FINGER_HALF_EXTENTS[0] * dx.abs()
                    + if dz >= 0.0 {
                        FINGERTIP_PAST_TCP * dz
                    } else {
                        (FINGER_LENGTH - FINGERTIP_PAST_TCP) * -dz
                    };
                hinge + u * reach + n * (LID_HALF_THICKNESS + extent - press)
            };
            let r = down(scene, closing_yaw(scene, &side) + rng.random_range(-0.1..0.1));
            let n_open = turn(open) * Vector3::z();
            let mut w = vec![
                wp(
                    tcp_at(open) + n_open * rng.random_range(0.03..0.05),
                    r,
                    GRIP_CLOSED,
                    jitter(rng, 3.0),
                ),
                wp(tcp_at(open + 0.02), r, GRIP_CLOSED, jitter(rng, 1.0)),
            ];
            let steps = 6;
            let last = -rng.random_range(0.01..0.03);
            for k in 1..=steps {
                let phi = open + (last - open) * k as f64 / steps as f64;
                w.push(wp(tcp_at(phi), r, GRIP_CLOSED, jitter(rng, 0.6)));
            }
            w.push(wp(
                tcp_at(last) + Vector3::new(0.0, 0.0, 0.06),
                r,
                GRIP_CLOSED,
                jitter(rng, 0.8),
            ));
            Ok((w, ""))
        }
        Task::TT => {
            let lever = object("lever")?;
            let Dynamics::Revolute { hinge, .. } = lever.dynamics else {
                return Err(fail("the lever is not on a revolute joint"));
            };
            let hinge = Point3::from(Vector3::from(hinge));
            let (_, _, heading) = lever.pose.rotation.euler_angles();
            let along = rng.random_range(-0.5..0.5) * LEVER_GRASP_HALF;
            let dz = rng.random_range(-0.002..0.002);
            let at = |beta: f64| {
                let dir = Vector3::new((heading + beta).cos(), (heading + beta).sin(), 0.0);
                hinge + dir * along + Vector3::new(0.0, 0.0, dz)
            };
            let closing = lever.pose.rotation * Vector3::y();
            let base = closing_yaw(scene, &closing) + rng.random_range(-0.05..0.05);
            // Either way round is a valid turn; the hand's yaw follows the lever, so pick
            // the direction and the grasp (fingers either side up) that keep the wrist's
            // last joint within range.
            let mut sense: f64 = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            let sweep = rng.random_range(85f64..95.0).to_radians();
            let flipped = base - PI * base.signum();
            let fits = |yaw: f64, s: f64| {
                (0..=4)
                    .map(|k| s * sweep * k as f64 / 4.0)
                    .all(|beta| wrist_fits(scene, &at(beta), yaw + beta))
            };
            let order = if rng.random_bool(0.5) { [base, flipped] } else { [flipped, base] };
            let yaw = match order.iter().find(|y| fits(**y, sense)) {
                Some(y) => *y,
                None => {
                    sense = -sense;
                    *order
                        .iter()
                        .find(|y| fits(**y, sense))
                        .ok_or_else(|| fail("no grasp keeps the wrist within its range"))?
                }
            };
            let variant = if sense > 0.0 { "counter-clockwise" } else { "clockwise" };
            let mut w = vec![
                wp(
                    at(0.0) + Vector3::new(0.0, 0.0, rng.random_range(0.07..0.11)),
                    down(scene, yaw),
                    GRIP_OPEN,
                    jitter(rng, 2.5),
                ),
                wp(at(0.0), down(scene, yaw), GRIP_OPEN, jitter(rng, 1.2)),
                wp(at(0.0), down(scene, yaw), GRIP_CLOSED, jitter(rng, 0.7)),
            ];
            let steps = 5;
            for k in 1..=steps {
                let beta = sense * sweep * k as f64 / steps as f64;
                w.push(wp(at(beta), down(scene, yaw + beta), GRIP_CLOSED, jitter(rng, 0.7)));
            }
            let end = at(sense * sweep);
            let r_end = down(scene, yaw + sense * sweep);
            w.push(wp(end, r_end, GRIP_OPEN, jitter(rng, 0.6)));
            w.push(wp(end + Vector3::new(0.0, 0.0, 0.06), r_end, GRIP_OPEN, jitter(rng, 0.8)));
            Ok((w, variant))
        }
        Task::PK => {
            let knife = object("knife")?;
            let board = object("board")?;
            let across = closing_yaw(scene, &(knife.pose.rotation * Vector3::y()))
                + rng.random_range(-0.05..0.05);
            let (_, _, knife_heading) = knife.pose.rotation.euler_angles();
            let (_, _, board_heading) = board.pose.rotation.euler_angles();
            let delta =
                fold_half_turn(board_heading - knife_heading) + rng.random_range(-0.05..0.05);
            let knife_axis = knife.pose.rotation * Vector3::x();
            let grasp = centre(knife)
                + knife_axis * rng.random_range(-0.02..0.02)
                + Vector3::new(0.0, 0.0, rng.random_range(-0.001..0.002));
            let board_x = board.pose.rotation * Vector3::x();
            let board_y = board.pose.rotation * Vector3::y();
            let place_centre = centre(board)
                + board_x * rng.random_range(-0.01..0.01)
                + board_y * rng.random_range(-0.003..0.003)
                + Vector3::new(
                    0.0,
                    0.0,
                    BOARD_HALF_EXTENTS[2] + KNIFE_HALF_THICKNESS + rng.random_range(0.004..0.01),
                );
            let carry = rng.random_range(0.12..0.18);
            let place_for = |turn: f64| {
                place_centre
                    + Rotation3::from_axis_angle(&Vector3::z_axis(), turn) * (grasp - centre(knife))
            };
            // Fingers either way round the bar, the knife turned onto the board's long axis
            // either end first: every pair the wrist reaches at both ends, turning by at
            // most 150 deg on the way.
            let pairs: Vec<(f64, f64)> = [across, across - PI, across + PI]
                .into_iter()
                .flat_map(|g| [delta, delta - PI, delta + PI].map(|d| (g, d)))
                .filter(|(_, d)| d.abs() <= MAX_CARRY_TURN)
                .filter(|(g, d)| {
                    let place = place_for(*d);
                    wrist_fits(scene, &grasp, *g)
                        && turn_fits(
                            scene,
                            &Point3::new(grasp.x, grasp.y, carry),
                            *g,
                            &Point3::new(place.x, place.y, carry),
                            g + d,
                        )
                        && wrist_fits(scene, &place, g + d)
                })
                .collect();
            if pairs.is_empty() {
                return Err(fail("no grasp and placing turn keep the wrist within its range"));
            }
            let (yaw_grasp, delta) = pairs[rng.random_range(0..pairs.len())];
            let r_grasp = down(scene, yaw_grasp);
            let r_place = down(scene, yaw_grasp + delta);
            let place = place_for(delta);
            Ok((
                [
                    &pick(rng, grasp, r_grasp, carry, 1.2)[..],
                    &[
                        // A longer carry for a larger turn keeps joint 7 under its speed limit.
                        wp(
                            Point3::new(place.x, place.y, carry),
                            r_place,
                            GRIP_CLOSED,
                            jitter(rng, 2.2) * (delta.abs() / 1.6).max(1.0),
                        ),
                        wp(place, r_place, GRIP_CLOSED, jitter(rng, 1.2)),
                        wp(place, r_place, GRIP_OPEN, jitter(rng, 0.6)),
                        wp(
                            place + Vector3::new(0.0, 0.0, 0.08),
                            r_place,
                            GRIP_OPEN,
                            jitter(rng, 0.8),
                        ),
                    ],
                ]
                .concat(),
                "",
            ))
        }
        Task::IP => {
            let peg_object = object("peg")?;
            let block = object("hole block")?;
            let (peg, hole) = (centre(peg_object), centre(block));
            // Off the peg's axis by at most 1.5 mm: the fingers close without pushing it,
            // so the peg sits in the hand where the expert planned it.
            let grasp =
                peg + Vector3::new(0.0, 0.0, PEG_HALF_LENGTH - 0.02) + noise3(rng, 0.0015, 0.004);
            let carry = rng.random_range(0.2..0.24);
            let hover = HOLE_DEPTH + PEG_HALF_LENGTH + rng.random_range(0.02..0.04);
            let inserted = PEG_HALF_LENGTH + rng.random_range(0.001..0.004);
            // Fingers on either pair of the peg's faces; the hand turns the peg square to
            // the hole's sides (the nearest of them, within 2 deg), the wrist in range.
            let first = face_grasp_yaw(scene, &peg_object.pose.rotation, rng);
            let second = if first > 0.0 { first - FRAC_PI_2 } else { first + FRAC_PI_2 };
            let hole_faces = closing_yaw(scene, &(block.pose.rotation * Vector3::x()));
            let noise = rng.random_range(-0.035..0.035);
            // The TCP that puts the peg's centre at `c` after the hand turned by `turn`.
            let tcp_for = |c: Point3<f64>, turn: f64| {
                c + Rotation3::from_axis_angle(&Vector3::z_axis(), turn) * (grasp - peg)
            };
            let (yaw_grasp, yaw_insert) = [first, second]
                .into_iter()
                .map(|g| (g, nearest_equivalent(hole_faces, FRAC_PI_2, g) + noise))
                .find(|(g, i)| {
                    let over = tcp_for(Point3::new(hole.x, hole.y, carry), i - g);
                    wrist_fits(scene, &grasp, *g)
                        && turn_fits(scene, &Point3::new(grasp.x, grasp.y, carry), *g, &over, *i)
                        && wrist_fits(
                            scene,
                            &tcp_for(Point3::new(hole.x, hole.y, inserted), i - g),
                            *i,
                        )
                })
                .ok_or_else(|| fail("no grasp keeps the wrist within its range"))?;
            let turn = yaw_insert - yaw_grasp;
            let (r, r_insert) = (down(scene, yaw_grasp), down(scene, yaw_insert));
            let end = tcp_for(Point3::new(hole.x, hole.y, inserted), turn);
            Ok((
                [
                    &pick(rng, grasp, r, carry, 1.5)[..],
                    &[
                        wp(
                            tcp_for(Point3::new(hole.x, hole.y, carry), turn),
                            r_insert,
                            GRIP_CLOSED,
                            jitter(rng, 2.0),
                        ),
                        wp(
                            tcp_for(Point3::new(hole.x, hole.y, hover), turn),
                            r_insert,
                            GRIP_CLOSED,
                            jitter(rng, 1.2),
                        ),
                        wp(end, r_insert, GRIP_CLOSED, jitter(rng, 1.5)),
                        wp(end, r_insert, GRIP_OPEN, jitter(rng, 0.6)),
                        wp(
                            end + Vector3::new(0.0, 0.0, 0.1),
                            r_insert,
                            GRIP_OPEN,
                            jitter(rng, 0.8),
                        ),
                    ],
                ]
                .concat(),
                "",
            ))
        }
        _ => Err(fail("not a part-2 task")),
    }
}
