//! f32 tensor files (safetensors) with string metadata, written atomically and only when every value
//! is finite, read back with shape and size checks.

use super::atomic_write;
use safetensors::{tensor::TensorView, Dtype, SafeTensors};
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum TensorFileError {
    #[error("{path}: cannot read: {err}")]
    Read { path: String, err: std::io::Error },
    #[error("{path}: cannot write: {err}")]
    Write { path: String, err: std::io::Error },
    #[error("{path}: not a valid safetensors file: {reason}")]
    Format { path: String, reason: String },
    #[error("{path}: tensor `{name}` has a non-finite value at index {index}; refusing to write it")]
    NonFinite { path: String, name: String, index: usize },
    #[error("{path}: {what}")]
    Content { path: String, what: String },
}

/// One named f32 tensor.
#[derive(Clone, Debug, PartialEq)]
pub struct Tensor {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

/// Contents of a tensor file.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TensorFile {
    pub metadata: BTreeMap<String, String>,
    pub tensors: BTreeMap<String, Tensor>,
}

impl TensorFile {
    /// Metadata value or a clear error naming the key.
    pub fn meta(&self, path: &Path, key: &str) -> Result<&str, TensorFileError> {
        self.metadata.get(key).map(|s| s.as_str()).ok_or_else(|| TensorFileError::Content { path: path.display().to_string(), what: format!("metadata key `{key}` is missing") })
    }

    /// Metadata value parsed, or an error naming key and expectation.
    pub fn meta_parse<V: std::str::FromStr>(&self, path: &Path, key: &str, expected: &str) -> Result<V, TensorFileError> {
        self.meta(path, key)?
            .parse()
            .map_err(|_| TensorFileError::Content { path: path.display().to_string(), what: format!("metadata key `{key}`: expected {expected}") })
    }

    /// A tensor with exactly `shape`.
    pub fn take(&mut self, path: &Path, name: &str, shape: &[usize]) -> Result<Vec<f32>, TensorFileError> {
        let t = self.tensors.remove(name).ok_or_else(|| TensorFileError::Content { path: path.display().to_string(), what: format!("tensor `{name}` is missing") })?;
        if t.shape != shape {
            return Err(TensorFileError::Content { path: path.display().to_string(), what: format!("tensor `{name}` has shape {:?}, expected {:?}", t.shape, shape) });
        }
        Ok(t.data)
    }
}

/// Write tensors atomically; refuses non-finite values (nothing is written then).
pub fn write_tensors(path: &Path, file: &TensorFile) -> Result<(), TensorFileError> {
    let p = path.display().to_string();
    for (name, t) in &file.tensors {
        if let Some(index) = t.data.iter().position(|v| !v.is_finite()) {
            return Err(TensorFileError::NonFinite { path: p, name: name.clone(), index });
        }
        assert_eq!(t.shape.iter().product::<usize>(), t.data.len(), "tensor {name} shape/data mismatch");
    }
    let bytes: Vec<(String, Vec<u8>, Vec<usize>)> =
        file.tensors.iter().map(|(n, t)| (n.clone(), t.data.iter().flat_map(|v| v.to_le_bytes()).collect(), t.shape.clone())).collect();
    let views = bytes
        .iter()
        .map(|(n, b, s)| TensorView::new(Dtype::F32, s.clone(), b).map(|v| (n.clone(), v)))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| TensorFileError::Format { path: p.clone(), reason: e.to_string() })?;
    let meta: HashMap<String, String> = file.metadata.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
    let buf = safetensors::serialize(views, Some(meta)).map_err(|e| TensorFileError::Format { path: p.clone(), reason: e.to_string() })?;
    let buf = canonical_header(buf).map_err(|reason| TensorFileError::Format { path: p.clone(), reason })?;
    atomic_write(path, &buf).map_err(|e| TensorFileError::Write { path: p, err: e })
}

/// Rewrite a serialized safetensors buffer's JSON header with its keys sorted (the crate writes the
/// metadata from a `HashMap`, whose order changes from process to process), so the same tensors and
/// metadata always give the same bytes. Layout: `u64 LE header length`, the header padded with spaces
/// to a multiple of 8 bytes, then the data (offsets are relative to the data, so they are unchanged).
fn canonical_header(buf: Vec<u8>) -> Result<Vec<u8>, String> {
    let n = u64::from_le_bytes(buf[..8].try_into().expect("8 bytes")) as usize;
    let header: serde_json::Value = serde_json::from_slice(&buf[8..8 + n]).map_err(|e| e.to_string())?;
    let mut json = serde_json::to_vec(&header).map_err(|e| e.to_string())?; // serde_json's map is sorted
    json.resize(json.len().div_ceil(8) * 8, b' ');
    let mut out = Vec::with_capacity(8 + json.len() + buf.len() - 8 - n);
    out.extend_from_slice(&(json.len() as u64).to_le_bytes());
    out.extend_from_slice(&json);
    out.extend_from_slice(&buf[8 + n..]);
    Ok(out)
}

/// A tensor file's metadata value `key`, reading only the header (not the tensors): `None` when the
/// file cannot be read, is not safetensors, or lacks the key.
pub fn read_metadata_value(path: &Path, key: &str) -> Option<String> {
    use std::io::Read;
    let mut f = std::fs::File::open(path).ok()?;
    let mut len = [0u8; 8];
    f.read_exact(&mut len).ok()?;
    let n = u64::from_le_bytes(len);
    // safetensors' own limit on the header
    if n > 100_000_000 {
        return None;
    }
    let mut header = vec![0u8; n as usize];
    f.read_exact(&mut header).ok()?;
    let v: serde_json::Value = serde_json::from_slice(&header).ok()?;
    v.get("__metadata__")?.get(key)?.as_str().map(str::to_string)
}

/// Read every f32 tensor and the metadata; other dtypes, truncation and non-finite values are errors.
pub fn read_tensors(path: &Path) -> Result<TensorFile, TensorFileError> {
    let p = path.display().to_string();
    let buf = std::fs::read(path).map_err(|e| TensorFileError::Read { path: p.clone(), err: e })?;
    let (_, md) = SafeTensors::read_metadata(&buf).map_err(|e| TensorFileError::Format { path: p.clone(), reason: e.to_string() })?;
    let st = SafeTensors::deserialize(&buf).map_err(|e| TensorFileError::Format { path: p.clone(), reason: e.to_string() })?;
    let mut out = TensorFile { metadata: md.metadata().clone().unwrap_or_default().into_iter().collect(), tensors: BTreeMap::new() };
    for (name, view) in st.tensors() {
        if view.dtype() != Dtype::F32 {
            return Err(TensorFileError::Content { path: p, what: format!("tensor `{name}` has dtype {:?}, expected F32", view.dtype()) });
        }
        let data: Vec<f32> = view.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
        if let Some(i) = data.iter().position(|v| !v.is_finite()) {
            return Err(TensorFileError::Content { path: p, what: format!("tensor `{name}` has a non-finite value at index {i}") });
        }
        out.tensors.insert(name, Tensor { shape: view.shape().to_vec(), data });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The crate writes metadata from a `HashMap` (a random order per map); the canonical header makes
    /// the bytes a function of the content. Many metadata keys make an unsorted order near certain.
    #[test]
    fn same_content_same_bytes() {
        let d = tempfile::tempdir().unwrap();
        let mut f = TensorFile::default();
        for k in 0..12 {
            f.metadata.insert(format!("key{k}"), format!("v{k}"));
        }
        f.tensors.insert("b".into(), Tensor { shape: vec![3], data: vec![1.0, 2.0, 3.0] });
        f.tensors.insert("a".into(), Tensor { shape: vec![1], data: vec![4.0] });
        let first = d.path().join("0.safetensors");
        write_tensors(&first, &f).unwrap();
        let bytes = std::fs::read(&first).unwrap();
        assert_eq!((u64::from_le_bytes(bytes[..8].try_into().unwrap()) % 8), 0, "header padded to 8 bytes");
        for i in 1..6 {
            let p = d.path().join(format!("{i}.safetensors"));
            write_tensors(&p, &f).unwrap();
            assert_eq!(std::fs::read(&p).unwrap(), bytes, "write {i} differs");
        }
        assert_eq!(read_tensors(&first).unwrap(), f);
    }

    #[test]
    fn round_trip_and_refusals() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("t.safetensors");
        let mut f = TensorFile::default();
        f.metadata.insert("k".into(), "v".into());
        f.tensors.insert("a".into(), Tensor { shape: vec![2, 3], data: vec![1.0, 2.0, 3.0, 4.0, 5.0, -6.0] });
        write_tensors(&p, &f).unwrap();
        let mut back = read_tensors(&p).unwrap();
        assert_eq!(back, f);
        assert!(back.take(&p, "a", &[3, 2]).unwrap_err().to_string().contains("shape"));
        // non-finite: refused, old file kept
        let mut bad = f.clone();
        bad.tensors.get_mut("a").unwrap().data[4] = f32::NAN;
        assert!(write_tensors(&p, &bad).unwrap_err().to_string().contains("non-finite"));
        assert_eq!(read_tensors(&p).unwrap(), f);
        // truncated file
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() - 3]).unwrap();
        assert!(read_tensors(&p).is_err());
        std::fs::write(&p, b"").unwrap();
        assert!(read_tensors(&p).is_err());
    }
}
