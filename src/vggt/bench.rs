//! The satellite-wise path's cost against the vanilla joint attention: K candidates matched
//! against S UAV frames either satellite-wise (each candidate's queries attend to the UAV
//! tokens only: linear in K) or by running VGGT on all S + K frames together (every frame
//! attends to every frame: quadratic in S + K).

use burn::tensor::{Device, Distribution, Tensor};

use crate::vggt::{Vggt, VggtError};

/// One row: K, satellite-wise and joint forward times in milliseconds.
pub struct Timing {
    pub k: usize,
    pub satwise_ms: f64,
    pub joint_ms: f64,
}

fn random(n: usize, size: usize, device: &Device) -> Tensor<4> {
    Tensor::random([n, 3, size, size], Distribution::Uniform(0.0, 1.0), device)
}

/// Times both paths for each K in `ks` with `s` UAV frames of `size`² pixels (a multiple of the
/// patch size), reading one output back so that lazy backends finish their work.
pub fn satwise_scaling(
    model: &Vggt,
    s: usize,
    size: usize,
    ks: &[usize],
    device: &Device,
) -> Result<Vec<Timing>, VggtError> {
    let read = |t: Tensor<2>| {
        t.try_into_vec_as::<f32>()
            .map(|_| ())
            .map_err(|e| VggtError::TensorData {
                name: "pose_enc".into(),
                reason: format!("{e:?}"),
            })
    };
    let uav = random(s, size, device);
    let mut out = Vec::new();
    for &k in ks {
        let sat = random(k, size, device);
        let t = web_time::Instant::now();
        read(
            model
                .forward_satwise(uav.clone(), sat.clone())?
                .sat_pose_enc,
        )?;
        let satwise_ms = t.elapsed().as_secs_f64() * 1e3;
        let t = web_time::Instant::now();
        let joint = model.forward(Tensor::cat(vec![uav.clone(), sat], 0))?;
        read(
            joint
                .pose_enc_iters
                .last()
                .cloned()
                .unwrap_or(joint.pose_enc_iters[0].clone()),
        )?;
        let joint_ms = t.elapsed().as_secs_f64() * 1e3;
        out.push(Timing {
            k,
            satwise_ms,
            joint_ms,
        });
    }
    Ok(out)
}
