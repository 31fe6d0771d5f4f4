use thiserror::Error;

/// Errors of the geometry crate.
#[derive(Debug, Error)]
pub enum GeometryError {
    #[error("pose is not a rigid transform: {0}")]
    NotRigid(String),
    #[error("pose contains a non-finite value")]
    NonFinitePose,
    #[error("invalid intrinsics: {0}")]
    InvalidIntrinsics(String),
    #[error("depth map is {got_w}×{got_h} but the camera is {want_w}×{want_h}")]
    DepthSize { got_w: u32, got_h: u32, want_w: u32, want_h: u32 },
    #[error("depth map has {got} values for {w}×{h} pixels")]
    DepthLength { got: usize, w: u32, h: u32 },
    #[error("invalid parameter: {0}")]
    InvalidParameter(String),
}

/// Result alias of the geometry crate.
pub type Result<T, E = GeometryError> = std::result::Result<T, E>;
