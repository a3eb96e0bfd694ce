//! Satellite-wise attention (fixture README): K satellite candidates are matched against S UAV
//! frames. Satellite frames use the "other frame" camera/register slot, run every frame block on
//! their own, and in every global block attend with their own queries to keys/values computed
//! from the UAV tokens only (see `Aggregator::forward`). Cost is linear in K.

use burn::tensor::Tensor;

use crate::vggt::aggregator::{AggOutput, SatAggOutput};
use crate::vggt::camera_head::decode_pose;
use crate::vggt::{Vggt, VggtError};

/// Outputs of [`Vggt::forward_satwise`].
pub struct SatwiseOutput {
    /// `[1, S, T, 2E]` per kept block (identical to plain VGGT on the UAV frames).
    pub uav_aggregated: Vec<Tensor<4>>,
    /// `[K, 1, T', 2E]` per kept block.
    pub sat_aggregated: Vec<Tensor<4>>,
    /// Block indices of the two lists above.
    pub aggregated_layers: Vec<usize>,
    /// `[K, 9]`: candidate entry of the camera head run on `[UAV frames..., candidate i]`.
    pub sat_pose_enc: Tensor<2>,
    /// `[K, S, 9]`: UAV entries of those same runs.
    pub uav_pose_enc_with_sat: Tensor<3>,
    /// Candidate cameras decoded from `sat_pose_enc`: `[K, 3, 4]` and `[K, 3, 3]`.
    pub sat_extrinsic: Tensor<3>,
    pub sat_intrinsic: Tensor<3>,
    /// `[K, H', W', 1]`
    pub sat_depth: Tensor<4>,
    /// `[K, H', W']`
    pub sat_depth_conf: Tensor<3>,
    /// `[K, H', W', 3]`
    pub sat_world_points: Tensor<4>,
    /// `[K, H', W']`
    pub sat_world_points_conf: Tensor<3>,
}

/// The candidates' cameras and last-block tokens: what validating candidates needs, without
/// the DPT heads ([`Vggt::satwise_cameras`]).
pub struct SatwiseCameras {
    /// `[K, 3, 4]` OpenCV camera-from-world in the UAV frame-0 world, `[K, 3, 3]`.
    pub sat_extrinsic: Tensor<3>,
    pub sat_intrinsic: Tensor<3>,
    /// The last block's concat(frame, global) `[1, S, T, 2E]` and `[K, 1, T', 2E]`.
    pub uav_tokens: Tensor<4>,
    pub sat_tokens: Tensor<4>,
}

/// The aggregation and camera head of the satellite-wise path.
struct Core {
    uav: AggOutput,
    sat: SatAggOutput,
    /// `[K, S + 1, 9]`: the camera head's last iteration on each `[UAV frames..., candidate]`.
    pose: Tensor<3>,
    s: usize,
    k: usize,
    hs: usize,
    ws: usize,
}

impl Vggt {
    /// Aggregates UAV frames and candidates keeping the blocks `keep` (which hold the last one)
    /// and runs the camera head on each candidate's sequence.
    fn satwise_core(
        &self,
        uav_images: Tensor<4>,
        sat_images: Tensor<4>,
        keep: &[usize],
    ) -> Result<Core, VggtError> {
        let (s, _, _) = self.check_images("uav_images", &uav_images)?;
        let (k, hs, ws) = self.check_images("sat_images", &sat_images)?;
        let (uav, sat) = self
            .aggregator
            .forward(uav_images, Some(sat_images), keep, self.budget);
        let Some(sat) = sat else {
            return Err(VggtError::Config(
                "satellite path produced no output".into(),
            ));
        };
        let last = self.config().depth - 1;
        let u = self.layer(&uav.aggregated, &uav.layers, last);
        let c = self.layer(&sat.aggregated, &sat.layers, last);
        let e2 = u.dims()[3];
        // K sequences [UAV camera tokens..., candidate i camera token]
        let u_cam = u.narrow(2, 0, 1).reshape([1, s, e2]).repeat_dim(0, k);
        let c_cam = c.narrow(2, 0, 1).reshape([k, 1, e2]);
        let iters = self
            .camera_head
            .forward(Tensor::cat(vec![u_cam, c_cam], 1), self.budget);
        let pose = iters[iters.len() - 1].clone();
        Ok(Core {
            uav,
            sat,
            pose,
            s,
            k,
            hs,
            ws,
        })
    }

    /// The candidates' cameras and last-block tokens only (no DPT heads, one block kept).
    pub fn satwise_cameras(
        &self,
        uav_images: Tensor<4>,
        sat_images: Tensor<4>,
    ) -> Result<SatwiseCameras, VggtError> {
        let last = self.config().depth - 1;
        let c = self.satwise_core(uav_images, sat_images, &[last])?;
        let sat_pose_enc = c.pose.narrow(1, c.s, 1).reshape([c.k, 9]);
        let (sat_extrinsic, sat_intrinsic) = decode_pose(sat_pose_enc, c.hs, c.ws);
        Ok(SatwiseCameras {
            sat_extrinsic,
            sat_intrinsic,
            uav_tokens: self.layer(&c.uav.aggregated, &c.uav.layers, last),
            sat_tokens: self.layer(&c.sat.aggregated, &c.sat.layers, last),
        })
    }

    /// `uav_images` `[S, 3, H, W]`, `sat_images` `[K, 3, H', W']`, values in [0, 1].
    pub fn forward_satwise(
        &self,
        uav_images: Tensor<4>,
        sat_images: Tensor<4>,
    ) -> Result<SatwiseOutput, VggtError> {
        let Core {
            uav,
            sat,
            pose,
            s,
            k,
            hs,
            ws,
        } = self.satwise_core(uav_images, sat_images, &self.config().used_layers())?;
        let sat_pose_enc = pose.clone().narrow(1, s, 1).reshape([k, 9]);
        let uav_pose_enc_with_sat = pose.narrow(1, 0, s);
        let (sat_extrinsic, sat_intrinsic) = decode_pose(sat_pose_enc.clone(), hs, ws);
        let d = self.run_dpt(&self.depth_head, &sat.aggregated, &sat.layers, k, hs, ws);
        let p = self.run_dpt(&self.point_head, &sat.aggregated, &sat.layers, k, hs, ws);
        Ok(SatwiseOutput {
            uav_aggregated: uav.aggregated,
            sat_aggregated: sat.aggregated,
            aggregated_layers: uav.layers,
            sat_pose_enc,
            uav_pose_enc_with_sat,
            sat_extrinsic,
            sat_intrinsic,
            sat_depth: d.0,
            sat_depth_conf: d.1,
            sat_world_points: p.0,
            sat_world_points_conf: p.1,
        })
    }
}
