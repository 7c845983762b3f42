//! The collision geometry of the arm: link capsules, the hand and finger boxes.

use super::*;

/// One of the arm's collision capsules: a segment between two points, each fixed in a
/// link frame, and a radius.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkCapsule {
    /// Name, for collision reports.
    pub name: &'static str,
    /// Frame of the first end point: 0 = base, 1..=7 = joint frames, 8 = flange.
    pub frame_a: usize,
    /// First end point in `frame_a`.
    pub point_a: [f64; 3],
    /// Frame of the second end point.
    pub frame_b: usize,
    /// Second end point in `frame_b`.
    pub point_b: [f64; 3],
    /// Radius (metres).
    pub radius: f64,
    /// Whether this capsule rests on the table by design (the base), so table contact is
    /// not a collision.
    pub on_table: bool,
}

/// The arm's collision capsules, from the base to the flange. Radii follow the Panda's
/// link castings (about 6 cm near the shoulder, 4.5 cm at the flange).
pub const LINK_CAPSULES: [LinkCapsule; 6] = [
    LinkCapsule {
        name: "link0-1",
        frame_a: 0,
        point_a: [0.0, 0.0, 0.05],
        frame_b: 1,
        point_b: [0.0, 0.0, 0.0],
        radius: 0.07,
        on_table: true,
    },
    LinkCapsule {
        name: "link2-3",
        frame_a: 2,
        point_a: [0.0, 0.0, 0.0],
        frame_b: 3,
        point_b: [0.0, 0.0, 0.0],
        radius: 0.06,
        on_table: false,
    },
    LinkCapsule {
        name: "link4",
        frame_a: 3,
        point_a: [0.0, 0.0, 0.0],
        frame_b: 4,
        point_b: [0.0, 0.0, 0.0],
        radius: 0.06,
        on_table: false,
    },
    LinkCapsule {
        name: "link5",
        frame_a: 4,
        point_a: [0.0, 0.0, 0.0],
        frame_b: 5,
        point_b: [0.0, 0.0, 0.0],
        radius: 0.055,
        on_table: false,
    },
    LinkCapsule {
        name: "link6",
        frame_a: 6,
        point_a: [0.0, 0.0, 0.0],
        frame_b: 7,
        point_b: [0.0, 0.0, 0.0],
        radius: 0.05,
        on_table: false,
    },
    LinkCapsule {
        name: "link7",
        frame_a: 7,
        point_a: [0.0, 0.0, 0.0],
        frame_b: 8,
        point_b: [0.0, 0.0, -0.01],
        radius: 0.045,
        on_table: false,
    },
];

/// Half extents of the hand's box (hand frame: y is the finger-opening axis).
pub const HAND_HALF_EXTENTS: [f64; 3] = [0.03, 0.09, 0.029];
/// Centre of the hand's box along the hand's z axis (metres past the flange).
pub const HAND_CENTRE_Z: f64 = 0.029;
/// Half extents of one finger box (hand frame).
pub const FINGER_HALF_EXTENTS: [f64; 3] = [0.01, 0.006, 0.025];
/// Centre of the finger boxes along the hand's z axis; the tips end 5 mm past the TCP.
pub const FINGER_CENTRE_Z: f64 = TCP_OFFSET + 0.005 - 0.025;

/// Hand-from-finger transforms for a given opening (distance between the inner faces).
pub fn finger_offsets(opening: f64) -> [Isometry3<f64>; 2] {
    let w = opening.clamp(0.0, GRIPPER_MAX_OPENING);
    let y = w / 2.0 + FINGER_HALF_EXTENTS[1];
    [
        Isometry3::translation(0.0, y, FINGER_CENTRE_Z),
        Isometry3::translation(0.0, -y, FINGER_CENTRE_Z),
    ]
}

/// Which part of the arm a collision shape belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArmPart {
    /// One of the link capsules (index into [`LINK_CAPSULES`]).
    Link(usize),
    /// The hand's box.
    Hand,
    /// The left (+y) or right (-y) finger.
    Finger(usize),
}

impl ArmPart {
    /// A short name for collision reports.
    pub fn name(&self) -> &'static str {
        match self {
            ArmPart::Link(i) => LINK_CAPSULES[*i].name,
            ArmPart::Hand => "hand",
            ArmPart::Finger(0) => "left finger",
            ArmPart::Finger(_) => "right finger",
        }
    }

    /// Whether the part rests on the table by design.
    pub fn on_table(&self) -> bool {
        matches!(self, ArmPart::Link(i) if LINK_CAPSULES[*i].on_table)
    }
}

/// One world-frame collision shape of the arm.
#[derive(Clone)]
pub struct ArmShape {
    /// Which part it is.
    pub part: ArmPart,
    /// The parry shape.
    pub shape: parry3d::shape::SharedShape,
    /// Its world pose.
    pub pose: Isometry3<f64>,
}

/// The arm's collision shapes in their own frames, built once: link capsules (rigid in
/// their first end point's frame), the hand box and the two finger boxes.
#[derive(Clone)]
pub struct ArmGeometry {
    /// (part, shape) in the order [`ArmGeometry::world_poses`] returns poses.
    pub shapes: Vec<(ArmPart, parry3d::shape::SharedShape)>,
}

impl Default for ArmGeometry {
    fn default() -> Self {
        Self::new()
    }
}

impl ArmGeometry {
    /// Builds the shapes (the capsules' second end points are fixed in their first end
    /// point's frame because a joint's origin does not move in its parent's frame).
    pub fn new() -> Self {
        use parry3d::math::Vec3;
        use parry3d::shape::SharedShape;
        let frames = Panda.forward(&READY);
        let mut shapes = Vec::with_capacity(LINK_CAPSULES.len() + 3);
        for (i, c) in LINK_CAPSULES.iter().enumerate() {
            let frame_a = Panda::frame(&frames, c.frame_a);
            let b_world = Panda::frame(&frames, c.frame_b) * Point3::from(c.point_b);
            let b = frame_a.inverse_transform_point(&b_world);
            let shape = SharedShape::capsule(
                Vec3::new(c.point_a[0] as f32, c.point_a[1] as f32, c.point_a[2] as f32),
                Vec3::new(b.x as f32, b.y as f32, b.z as f32),
                c.radius as f32,
            );
            shapes.push((ArmPart::Link(i), shape));
        }
        let h = HAND_HALF_EXTENTS;
        shapes.push((ArmPart::Hand, SharedShape::cuboid(h[0] as f32, h[1] as f32, h[2] as f32)));
        let f = FINGER_HALF_EXTENTS;
        for i in 0..2 {
            shapes.push((
                ArmPart::Finger(i),
                SharedShape::cuboid(f[0] as f32, f[1] as f32, f[2] as f32),
            ));
        }
        ArmGeometry { shapes }
    }

    /// World poses of the shapes for a configuration's frames and a gripper opening.
    pub fn world_poses(frames: &LinkFrames, opening: f64) -> Vec<Isometry3<f64>> {
        let mut poses: Vec<Isometry3<f64>> =
            LINK_CAPSULES.iter().map(|c| Panda::frame(frames, c.frame_a)).collect();
        poses.push(frames.hand * Isometry3::translation(0.0, 0.0, HAND_CENTRE_Z));
        for offset in finger_offsets(opening) {
            poses.push(frames.hand * offset);
        }
        poses
    }

    /// Hand-from-shape poses of the hand box and fingers (the shapes after the capsules).
    pub fn hand_local_poses(opening: f64) -> [Isometry3<f64>; 3] {
        let [l, r] = finger_offsets(opening);
        [Isometry3::translation(0.0, 0.0, HAND_CENTRE_Z), l, r]
    }
}

/// The arm's collision shapes (link capsules, hand box, finger boxes) for a configuration
/// and gripper opening, in the world frame.
pub fn arm_shapes(frames: &LinkFrames, opening: f64) -> Vec<ArmShape> {
    let geometry = ArmGeometry::new();
    geometry
        .shapes
        .into_iter()
        .zip(ArmGeometry::world_poses(frames, opening))
        .map(|((part, shape), pose)| ArmShape { part, shape, pose })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn finger_offsets_follow_opening() {
        let [l, r] = finger_offsets(0.04);
        assert_relative_eq!(l.translation.y - r.translation.y, 0.04 + 2.0 * FINGER_HALF_EXTENTS[1]);
        let [l, _] = finger_offsets(1.0);
        assert_relative_eq!(l.translation.y, GRIPPER_MAX_OPENING / 2.0 + FINGER_HALF_EXTENTS[1]);
    }
}
