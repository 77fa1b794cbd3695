/// Everything that can be wrong with a dataset on disk; each names the file and what was expected.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error("{path}: no such file or directory")]
    NotFound { path: String },
    #[error("{path}: not a dataset (expected transforms_{{train,val,test}}.json or transforms.json)")]
    UnknownLayout { path: String },
    #[error("{path}: the {split} split is needed but the dataset has none (no {file})")]
    MissingSplit { path: String, split: &'static str, file: String },
    #[error("{path}: cannot read: {err}")]
    Io { path: String, err: std::io::Error },
    #[error("{path}: {err}")]
    Json { path: String, err: serde_json::Error },
    #[error("{path}: field `{field}`: expected {expected}")]
    Field { path: String, field: String, expected: String },
    #[error("{path}: image file is missing")]
    MissingImage { path: String },
    #[error("{path}: cannot read image: {reason}")]
    Image { path: String, reason: String },
    #[error("{path}: image has non-finite pixel values (NaN or inf)")]
    NonFinitePixels { path: String },
    #[error("{path}: a {width}x{height} image has no pixels left after downscaling by {downscale}")]
    TooSmall { path: String, width: usize, height: usize, downscale: usize },
    #[error("{path}: image is {actual_w}x{actual_h} but the intrinsics say {expected_w}x{expected_h}")]
    SizeMismatch { path: String, actual_w: usize, actual_h: usize, expected_w: usize, expected_h: usize },
    #[error("{path}: split `{split}` has no frames")]
    EmptySplit { path: String, split: &'static str },
    #[error("{path}: mixes masked images with an alpha channel ({with}) and opaque images without one ({without}); use one kind")]
    MixedAlpha { path: String, with: String, without: String },
    #[error("{path}: field `{field}`: lens distortion ({value}) is not supported; undistort the images first")]
    Distortion { path: String, field: String, value: f64 },
}
