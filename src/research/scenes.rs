//! The synthetic scenes of the thesis' experiments, rebuilt from the text.
//! World axes: z up for the outdoor and hallway scenes (the thesis' robot
//! world); for the A211 room the world is the first camera's frame.

use crate::geometry::{Intrinsics, Pose, Vec3};

/// A named 3D segment of a scene.
#[derive(Clone, Debug)]
pub struct SceneLine {
    pub id: String,
    pub a: Vec3,
    pub b: Vec3,
}

fn line(id: &str, a: [f64; 3], b: [f64; 3]) -> SceneLine {
    SceneLine { id: id.into(), a: Vec3::from(a), b: Vec3::from(b) }
}

/// The outdoor lampposts (x, y), 15 ft tall, 150 to 260 ft down the walkway.
pub const LAMPPOSTS: [(f64, f64); 5] = [(-20.0, 150.0), (22.0, 170.0), (-28.0, 200.0), (30.0, 230.0), (-35.0, 260.0)];

/// Section 2.6.1's outdoor camera: 512x484 pixels, 24x23 degrees.
pub fn outdoor_camera() -> Intrinsics {
    Intrinsics::from_fov(512.0, 484.0, 24.0, 23.0)
}

/// The outdoor camera 5 ft above the walkway, looking down it at the building.
pub fn outdoor_pose() -> Pose {
    Pose::look_at(&Vec3::new(0.0, 0.0, 5.0), &Vec3::new(0.0, 300.0, 12.0), &Vec3::z())
}

/// Section 2.6.1's line sets of 5, 10, 14 or 30 lines: a building corner
/// about 300 ft away (40 ft high), lampposts 150-260 ft away, a telephone
/// pole 50 ft away (its visible part), a sidewalk line and virtual lines.
pub fn outdoor_lines(n: usize) -> Vec<SceneLine> {
    let (b0, t0) = ([0.0, 300.0, 0.0], [0.0, 300.0, 40.0]);
    let (bl, tl) = ([-45.0, 340.0, 0.0], [-45.0, 340.0, 40.0]);
    let (br, tr) = ([48.0, 332.0, 0.0], [48.0, 332.0, 40.0]);
    // 5: the four corner edges (three of them meet at the roof corner: the
    // trihedral junction the thesis blames for r_then_t's failure) and a window line.
    let mut v = vec![
        line("corner", b0, t0),
        line("roof_left", t0, tl),
        line("roof_right", t0, tr),
        line("end_left", bl, tl),
        // On the right wall, 70 % of the way from the corner: with it on the
        // left wall, 90 px from the end edge, the 5-line set has a second,
        // lower minimum 15 ft away at 1 px of noise.
        line("window", [33.6, 322.4, 10.0], [33.6, 322.4, 30.0]),
    ];
    if n == 5 {
        return v;
    }
    // 10: the corner edges, five lampposts and the telephone pole (all vertical).
    v.truncate(4);
    let pole = ([-8.0, 50.0, 0.0], [-8.0, 50.0, 14.0]);
    v.push(line("pole", pole.0, pole.1));
    for (i, (x, y)) in LAMPPOSTS.iter().enumerate() {
        v.push(line(&format!("lamp{i}"), [*x, *y, 0.0], [*x, *y, 15.0]));
    }
    if n == 10 {
        return v;
    }
    // 14: three more building lines and the sidewalk edge.
    v.push(line("base_left", b0, bl));
    v.push(line("base_right", b0, br));
    v.push(line("end_right", br, tr));
    v.push(line("sidewalk", [4.0, 32.0, 0.0], [4.0, 140.0, 0.0]));
    if n == 14 {
        return v;
    }
    // 30: 16 virtual lines between real vertices. The thesis names 6 vertices,
    // which give only 15 pairs; we take 16 of the pairs of these 7.
    let verts = [t0, tl, tr, b0, [-8.0, 50.0, 14.0], [-20.0, 150.0, 15.0], [30.0, 230.0, 15.0]];
    let mut k = 0;
    'outer: for i in 0..verts.len() {
        for j in i + 1..verts.len() {
            let adjacent_edge = matches!((i, j), (0, 1) | (0, 2) | (0, 3));
            if adjacent_edge {
                continue; // already real lines
            }
            v.push(line(&format!("virtual{k}"), verts[i], verts[j]));
            k += 1;
            if k == 16 {
                break 'outer;
            }
        }
    }
    v
}

/// Section 2.6.2's hallway: 8 ft wide, 10 ft high, a door at the far end.
/// The camera is 40 ft from the door, 5 ft up, looking down the hallway.
pub fn hallway_pose() -> Pose {
    Pose::look_at(&Vec3::new(0.3, 0.0, 5.0), &Vec3::new(0.0, 40.0, 4.5), &Vec3::z())
}

/// The hallway's 10 lines: door frame (3), far wall-corner verticals (2),
/// far floor line, the two baseboards and the two wall-ceiling lines (only
/// their visible parts, 28 to 40 ft away, since the 24 degree field of view
/// sees the walls only from there on).
pub fn hallway_lines() -> Vec<SceneLine> {
    vec![
        line("door_left", [-1.5, 40.0, 0.0], [-1.5, 40.0, 7.0]),
        line("door_right", [1.5, 40.0, 0.0], [1.5, 40.0, 7.0]),
        line("door_top", [-1.5, 40.0, 7.0], [1.5, 40.0, 7.0]),
        line("corner_left", [-4.0, 40.0, 0.0], [-4.0, 40.0, 10.0]),
        line("corner_right", [4.0, 40.0, 0.0], [4.0, 40.0, 10.0]),
        line("floor_far", [-4.0, 40.0, 0.0], [4.0, 40.0, 0.0]),
        line("baseboard_left", [-4.0, 28.0, 0.0], [-4.0, 40.0, 0.0]),
        line("baseboard_right", [4.0, 28.0, 0.0], [4.0, 40.0, 0.0]),
        line("ceiling_left", [-4.0, 28.0, 10.0], [-4.0, 40.0, 10.0]),
        line("ceiling_right", [4.0, 28.0, 10.0], [4.0, 40.0, 10.0]),
    ]
}

/// Section 4.2.1's A211 room camera: 256x256 pixels, 29.27x22.86 degrees.
pub fn room_camera() -> Intrinsics {
    Intrinsics::from_fov(256.0, 256.0, 29.27, 22.86)
}

/// Nine corner points of a room 8 to 20 ft deep, in the first frame's camera axes.
pub fn room_points() -> Vec<(String, Vec3)> {
    [
        [-1.8, -1.2, 8.0],
        [2.2, 1.0, 9.0],
        [1.5, 0.2, 11.0],
        [-2.9, 1.5, 12.0],
        [3.0, -2.0, 13.0],
        [0.5, -2.6, 15.0],
        [-4.2, -2.5, 17.0],
        [4.4, 2.5, 18.0],
        [-1.0, 3.2, 20.0],
    ]
    .iter()
    .enumerate()
    .map(|(i, p)| (format!("a{}", i + 1), Vec3::from(*p)))
    .collect()
}

/// Frame 2 of A211: the robot moved 0.38 ft forward along the optical axis.
pub fn room_pose() -> Pose {
    Pose::from_center(nalgebra::UnitQuaternion::identity(), &Vec3::new(0.0, 0.0, 0.38))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every scene's lines and points project inside its image, in front of the camera.
    #[test]
    fn scenes_are_in_view() {
        let k = outdoor_camera();
        for n in [5, 10, 14, 30] {
            let lines = outdoor_lines(n);
            assert_eq!(lines.len(), n);
            for l in &lines {
                for p in [l.a, l.b] {
                    let uv = k.project(&outdoor_pose().transform(&p)).expect("in front");
                    assert!(k.contains(&uv), "outdoor {} at {uv:?}", l.id);
                }
            }
        }
        for l in hallway_lines() {
            for p in [l.a, l.b] {
                let uv = k.project(&hallway_pose().transform(&p)).expect("in front");
                assert!(k.contains(&uv), "hallway {} at {uv:?}", l.id);
            }
        }
        let k = room_camera();
        for (id, p) in room_points() {
            let uv = k.project(&room_pose().transform(&p)).expect("in front");
            assert!(k.contains(&uv), "room {id} at {uv:?}");
        }
    }
}
