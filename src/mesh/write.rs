//! Mesh and point-cloud files, chosen by extension, each written atomically.
//!
//! - `.ply`: binary little-endian PLY; vertices `x y z` (float), `nx ny nz` (float), `red green
//!   blue` (uchar, **sRGB-encoded**, as MeshLab and Blender read vertex colours); faces as
//!   `list uchar int vertex_indices`. A point cloud is the same without the face element.
//! - `.obj`: text; `v x y z r g b` (colours sRGB-encoded in [0, 1], the common extension MeshLab
//!   and Blender read), `vn`, and `f a//a b//b c//c` (1-based).
//! - `.glb`: binary glTF 2.0, one mesh of one triangle primitive: `POSITION`, `NORMAL`, `COLOR_0`
//!   (float VEC3, **linear**, as glTF specifies) and `u32` indices.
//!
//! Triangles wind counter-clockwise seen from outside (glTF's and OBJ's front faces).

use super::extract::Mesh;
use crate::io::atomic_write;
use crate::math::srgb::linear_to_srgb;
use std::fmt::Write as _;
use std::path::Path;

/// The mesh formats, by extension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MeshFormat {
    Ply,
    Obj,
    Glb,
}

impl MeshFormat {
    /// The format of `path`'s extension.
    pub fn from_path(path: &Path) -> Result<Self, String> {
        match path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
            Some("ply") => Ok(MeshFormat::Ply),
            Some("obj") => Ok(MeshFormat::Obj),
            Some("glb") => Ok(MeshFormat::Glb),
            _ => Err(format!("{}: unknown mesh format: expected a .ply, .obj or .glb file name", path.display())),
        }
    }
}

fn srgb8(c: [f32; 3]) -> [u8; 3] {
    c.map(|v| (linear_to_srgb(v.clamp(0.0, 1.0)) * 255.0).round() as u8)
}

/// The bytes of `mesh` in `format` (`faces = false`: only the vertices, a point cloud; PLY only).
pub fn encode(mesh: &Mesh, format: MeshFormat, faces: bool) -> Vec<u8> {
    match format {
        MeshFormat::Ply => ply(mesh, faces),
        MeshFormat::Obj => obj(mesh).into_bytes(),
        MeshFormat::Glb => glb(mesh),
    }
}

/// Write `mesh` to `path` (format from the extension), atomically.
pub fn write_mesh(path: &Path, mesh: &Mesh) -> Result<(), String> {
    let f = MeshFormat::from_path(path)?;
    crate::io::create_dir_all_for(path).map_err(|e| format!("{}: {e}", path.display()))?;
    atomic_write(path, &encode(mesh, f, true)).map_err(|e| format!("{}: cannot write: {e}", path.display()))
}

/// Write the vertices of `mesh` as a coloured point cloud (`.ply` only), atomically.
pub fn write_points(path: &Path, mesh: &Mesh) -> Result<(), String> {
    if MeshFormat::from_path(path)? != MeshFormat::Ply {
        return Err(format!("{}: a point cloud is written as .ply", path.display()));
    }
    crate::io::create_dir_all_for(path).map_err(|e| format!("{}: {e}", path.display()))?;
    atomic_write(path, &encode(mesh, MeshFormat::Ply, false)).map_err(|e| format!("{}: cannot write: {e}", path.display()))
}

fn ply(m: &Mesh, faces: bool) -> Vec<u8> {
    let s = &m.surface;
    let mut h = String::from("ply\nformat binary_little_endian 1.0\ncomment written by cnerf export (colours sRGB-encoded)\n");
    let _ = writeln!(h, "element vertex {}", s.positions.len());
    h.push_str("property float x\nproperty float y\nproperty float z\nproperty float nx\nproperty float ny\nproperty float nz\n");
    h.push_str("property uchar red\nproperty uchar green\nproperty uchar blue\n");
    if faces {
        let _ = writeln!(h, "element face {}", s.triangles.len());
        h.push_str("property list uchar int vertex_indices\n");
    }
    h.push_str("end_header\n");
    let mut b = h.into_bytes();
    for i in 0..s.positions.len() {
        for v in s.positions[i].to_array().into_iter().chain(m.normals[i].to_array()) {
            b.extend_from_slice(&v.to_le_bytes());
        }
        b.extend_from_slice(&srgb8(m.colours[i]));
    }
    if faces {
        for t in &s.triangles {
            b.push(3);
            for &i in t {
                b.extend_from_slice(&(i as i32).to_le_bytes());
            }
        }
    }
    b
}

fn obj(m: &Mesh) -> String {
    let s = &m.surface;
    let mut o = String::from("# written by cnerf export mesh (vertex colours sRGB-encoded)\n");
    for (p, c) in s.positions.iter().zip(&m.colours) {
        let c = srgb8(*c).map(|v| v as f32 / 255.0);
        let _ = writeln!(o, "v {} {} {} {:.4} {:.4} {:.4}", p.x, p.y, p.z, c[0], c[1], c[2]);
    }
    for n in &m.normals {
        let _ = writeln!(o, "vn {} {} {}", n.x, n.y, n.z);
    }
    for t in &s.triangles {
        let [a, b, c] = t.map(|i| i + 1);
        let _ = writeln!(o, "f {a}//{a} {b}//{b} {c}//{c}");
    }
    o
}

fn glb(m: &Mesh) -> Vec<u8> {
    let s = &m.surface;
    let nv = s.positions.len();
    let mut bin: Vec<u8> = Vec::with_capacity(nv * 36 + s.triangles.len() * 12);
    for p in &s.positions {
        p.to_array().iter().for_each(|v| bin.extend_from_slice(&v.to_le_bytes()));
    }
    for n in &m.normals {
        n.to_array().iter().for_each(|v| bin.extend_from_slice(&v.to_le_bytes()));
    }
    for c in &m.colours {
        c.iter().for_each(|v| bin.extend_from_slice(&v.clamp(0.0, 1.0).to_le_bytes()));
    }
    let idx_offset = bin.len();
    for t in &s.triangles {
        t.iter().for_each(|i| bin.extend_from_slice(&i.to_le_bytes()));
    }
    let (lo, hi) = s.positions.iter().fold((glam::Vec3::splat(f32::INFINITY), glam::Vec3::splat(f32::NEG_INFINITY)), |(a, b), p| (a.min(*p), b.max(*p)));
    let (lo, hi) = if nv == 0 { (glam::Vec3::ZERO, glam::Vec3::ZERO) } else { (lo, hi) };
    let vb = nv * 12;
    let json = serde_json::json!({
        "asset": {"version": "2.0", "generator": "cnerf export mesh"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "NORMAL": 1, "COLOR_0": 2}, "indices": 3, "mode": 4}]}],
        "buffers": [{"byteLength": bin.len()}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": vb, "target": 34962},
            {"buffer": 0, "byteOffset": vb, "byteLength": vb, "target": 34962},
            {"buffer": 0, "byteOffset": 2 * vb, "byteLength": vb, "target": 34962},
            {"buffer": 0, "byteOffset": idx_offset, "byteLength": s.triangles.len() * 12, "target": 34963},
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": nv, "type": "VEC3", "min": lo.to_array(), "max": hi.to_array()},
            {"bufferView": 1, "componentType": 5126, "count": nv, "type": "VEC3"},
            {"bufferView": 2, "componentType": 5126, "count": nv, "type": "VEC3"},
            {"bufferView": 3, "componentType": 5125, "count": s.triangles.len() * 3, "type": "SCALAR"},
        ],
    });
    let mut j = serde_json::to_vec(&json).expect("json");
    while !j.len().is_multiple_of(4) {
        j.push(b' ');
    }
    while !bin.len().is_multiple_of(4) {
        bin.push(0);
    }
    let total = 12 + 8 + j.len() + 8 + bin.len();
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(j.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&j);
    out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(&bin);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::marching::Surface;
    use glam::Vec3;

    fn tetra() -> Mesh {
        let positions = vec![Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::Z];
        let triangles = vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]];
        let normals = positions.iter().map(|p| (*p - Vec3::splat(0.25)).normalize()).collect();
        Mesh { surface: Surface { positions, triangles }, normals, colours: vec![[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.2159, 0.2159, 0.2159]] }
    }

    #[test]
    fn ply_layout() {
        let b = encode(&tetra(), MeshFormat::Ply, true);
        let end = b.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
        let head = std::str::from_utf8(&b[..end]).unwrap();
        assert!(head.contains("element vertex 4\n") && head.contains("element face 4\n"));
        // 4 vertices of 27 bytes, 4 faces of 13
        assert_eq!(b.len() - end, 4 * 27 + 4 * 13);
        let v3 = &b[end + 3 * 27..end + 4 * 27];
        assert_eq!(f32::from_le_bytes(v3[8..12].try_into().unwrap()), 1.0, "z of vertex 3");
        assert_eq!(&v3[24..27], &[128, 128, 128], "linear 0.2159 is sRGB 128");
        let f1 = &b[end + 4 * 27 + 13..end + 4 * 27 + 26];
        assert_eq!(f1[0], 3);
        assert_eq!(i32::from_le_bytes(f1[9..13].try_into().unwrap()), 3);
        let pts = encode(&tetra(), MeshFormat::Ply, false);
        assert!(!std::str::from_utf8(&pts[..pts.len() - 4 * 27]).unwrap().contains("face"));
    }

    #[test]
    fn obj_and_glb_layout() {
        let o = String::from_utf8(encode(&tetra(), MeshFormat::Obj, true)).unwrap();
        assert!(o.contains("\nv 0 0 1 0.5020 0.5020 0.5020\n"), "{o}");
        assert!(o.contains("\nf 2//2 3//3 4//4\n"));
        let g = encode(&tetra(), MeshFormat::Glb, true);
        assert_eq!(&g[0..4], b"glTF");
        assert_eq!(u32::from_le_bytes(g[8..12].try_into().unwrap()) as usize, g.len());
        let jl = u32::from_le_bytes(g[12..16].try_into().unwrap()) as usize;
        assert_eq!(&g[16..20], b"JSON");
        let j: serde_json::Value = serde_json::from_slice(&g[20..20 + jl]).unwrap();
        assert_eq!(j["accessors"][0]["max"], serde_json::json!([1.0, 1.0, 1.0]));
        assert_eq!(j["accessors"][3]["count"], 12);
        let bl = u32::from_le_bytes(g[20 + jl..24 + jl].try_into().unwrap()) as usize;
        assert_eq!(&g[24 + jl..28 + jl], b"BIN\0");
        assert_eq!(bl, 4 * 36 + 4 * 12);
        let bin = &g[28 + jl..];
        // the last index is the last triangle's last vertex
        assert_eq!(u32::from_le_bytes(bin[bl - 4..bl].try_into().unwrap()), 3);
        // COLOR_0 stays linear
        assert_eq!(f32::from_le_bytes(bin[4 * 24 + 9 * 4..4 * 24 + 10 * 4].try_into().unwrap()), 0.2159);
        assert!(MeshFormat::from_path(Path::new("a.stl")).unwrap_err().contains(".ply, .obj or .glb"));
    }
}
