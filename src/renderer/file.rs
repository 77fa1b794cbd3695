//! Renderer files: safetensors with one tensor per parameter block (shapes `[inputs, outputs]`) and
//! metadata `format`, `id`, `spec` (JSON).

use super::{Layout, Renderer, RendererSpec};
use crate::io::tensors::{read_tensors, write_tensors, Tensor, TensorFile, TensorFileError};
use std::path::Path;

pub const RENDERER_FORMAT: &str = "cnerf-renderer-1";

pub fn save_renderer(path: &Path, r: &Renderer<f32>) -> Result<(), TensorFileError> {
    check_renderer(path, r)?;
    let mut f = TensorFile::default();
    f.metadata.insert("format".into(), RENDERER_FORMAT.into());
    f.metadata.insert("id".into(), r.id.clone());
    f.metadata.insert("spec".into(), serde_json::to_string(&r.spec).expect("spec serialises"));
    for (name, range, shape) in Layout::new().blocks() {
        f.tensors.insert(name.into(), Tensor { shape: shape.to_vec(), data: r.params[range].to_vec() });
    }
    write_tensors(path, &f)
}

/// Open read-only and parse.
pub fn load_renderer(path: &Path) -> Result<Renderer<f32>, TensorFileError> {
    let mut f = read_tensors(path)?;
    let content = |what: String| TensorFileError::Content { path: path.display().to_string(), what };
    let format = f.meta(path, "format")?;
    if format != RENDERER_FORMAT {
        return Err(content(format!("metadata `format` is `{format}`, expected `{RENDERER_FORMAT}`")));
    }
    let id = f.meta(path, "id")?.to_string();
    let spec: RendererSpec = serde_json::from_str(f.meta(path, "spec")?).map_err(|e| content(format!("metadata `spec`: {e}")))?;
    let l = Layout::new();
    let mut params = vec![0.0f32; l.total];
    for (name, range, shape) in l.blocks() {
        let data = f.take(path, name, &shape)?;
        params[range].copy_from_slice(&data);
    }
    let r = Renderer { spec, id, params };
    check_renderer(path, &r)?;
    Ok(r)
}

/// Parameters within `±VALUE_ABS_MAX` (checked before writing and after reading).
pub fn check_renderer(path: &Path, r: &Renderer<f32>) -> Result<(), TensorFileError> {
    if let Some((i, x)) = crate::math::first_out_of_range(&r.params) {
        return Err(TensorFileError::Content {
            path: path.display().to_string(),
            what: format!("renderer parameter {i} is {x}, outside the supported range ±{} (a diverged or corrupt renderer)", crate::math::VALUE_ABS_MAX),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("r.safetensors");
        let r: Renderer<f32> = Renderer::init(RendererSpec { view_dependent: false }, 11);
        save_renderer(&p, &r).unwrap();
        assert_eq!(load_renderer(&p).unwrap(), r);
        let mut bad = r.clone();
        bad.params[7] = -3e4;
        assert!(save_renderer(&p, &bad).unwrap_err().to_string().contains("parameter 7"));
        assert_eq!(load_renderer(&p).unwrap(), r);
    }
}
