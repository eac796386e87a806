//! Poses as port values: `x;y;z;qx;qy;qz;qw` (metres, unit quaternion), the shortest
//! decimal that reads back to the same `f64`.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

pub fn format_pose(p: &Isometry3<f64>) -> String {
    let t = p.translation.vector;
    let q = p.rotation.quaternion().coords; // i, j, k, w
    format!(
        "{};{};{};{};{};{};{}",
        t.x, t.y, t.z, q[0], q[1], q[2], q[3]
    )
}

pub fn parse_pose(s: &str) -> Result<Isometry3<f64>, String> {
    let parts: Vec<&str> = s.split(';').collect();
    if parts.len() != 7 {
        return Err(format!(
            "expected a pose `x;y;z;qx;qy;qz;qw` (7 numbers), found `{s}`"
        ));
    }
    let mut v = [0.0f64; 7];
    for (i, p) in parts.iter().enumerate() {
        v[i] = p
            .trim()
            .parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| format!("`{p}` in pose `{s}` is not a finite number"))?;
    }
    let q = Quaternion::new(v[6], v[3], v[4], v[5]);
    let n = q.norm();
    if (n - 1.0).abs() > 1e-3 {
        return Err(format!(
            "the quaternion of pose `{s}` is not unit (norm {n})"
        ));
    }
    Ok(Isometry3::from_parts(
        Translation3::new(v[0], v[1], v[2]),
        UnitQuaternion::new_normalize(q),
    ))
}
