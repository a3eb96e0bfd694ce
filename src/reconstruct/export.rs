//! Writing a reconstruction for outside viewers: the points as binary PLY (with their
//! confidence), the cameras as JSON.

use super::Reconstruction;

/// Binary little-endian PLY: x, y, z (f32), red, green, blue (u8), confidence (f32).
pub fn ply(r: &Reconstruction) -> Vec<u8> {
    let header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment uavloc {} reconstruction, local frame\n\
element vertex {}\nproperty float x\nproperty float y\nproperty float z\n\
property uchar red\nproperty uchar green\nproperty uchar blue\nproperty float confidence\nend_header\n",
        r.engine,
        r.points.len()
    );
    let mut out = header.into_bytes();
    out.reserve(r.points.len() * 19);
    for p in &r.points {
        for v in p.xyz.iter() {
            out.extend_from_slice(&(*v as f32).to_le_bytes());
        }
        out.extend_from_slice(&p.rgb);
        out.extend_from_slice(&p.confidence.to_le_bytes());
    }
    out
}

/// Each frame's camera-to-world rotation (columns: camera x, y, z axes), centre, focal length
/// and error, as JSON.
pub fn cameras_json(r: &Reconstruction, names: &[String]) -> serde_json::Value {
    let frames: Vec<serde_json::Value> = r
        .frames
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let pose = f.camera_to_world.map(|p| {
                let m = p.r;
                serde_json::json!({
                    "rotation": [[m[(0, 0)], m[(0, 1)], m[(0, 2)]], [m[(1, 0)], m[(1, 1)], m[(1, 2)]], [m[(2, 0)], m[(2, 1)], m[(2, 2)]]],
                    "center": [p.t.x, p.t.y, p.t.z],
                })
            });
            serde_json::json!({
                "image": names.get(i),
                "width": f.width, "height": f.height,
                "focal_px": f.intrinsics.f, "principal_point": [f.intrinsics.cx, f.intrinsics.cy],
                "distortion": f.intrinsics.radial,
                "camera_to_world": pose,
                "error": f.error,
            })
        })
        .collect();
    serde_json::json!({
        "engine": r.engine,
        "frames": frames,
        "points": r.points.len(),
        "sparse_points": r.sparse.len(),
        "warnings": r.warnings,
        "timings_ms": r.timings_ms.iter().map(|(k, v)| (k.to_string(), serde_json::json!(v))).collect::<serde_json::Map<_, _>>(),
    })
}
