//! Stages 2–5: ground plane and BEV, retrieval, candidate alignment and validation, absolute pose.

pub mod absolute;
pub mod bev;
pub mod ground;
