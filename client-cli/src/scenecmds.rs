//! `import`, `scenes`, `stats`, `retessellate`: the same output embedded or with --server.

use crate::args::{ImportCmdArgs, JsonArgs, RetessellateArgs, StatsArgs};
use crate::backend::{Backend, PartLine};
use crate::failure::Failure;
use cadmesh_engine::progress::Progress;

fn print_parts(parts: &[PartLine]) {
    for p in parts {
        println!(
            "  {}  {}  ×{}  {} triangles, {} vertices",
            p.id, p.name, p.instances, p.triangles, p.vertices
        );
    }
}

pub fn import(b: &mut Backend, a: &ImportCmdArgs, progress: &Progress) -> Result<(), Failure> {
    let options = a.import.options()?;
    let codepage = a.import.codepage.clone().unwrap_or_default();
    let r = b.import(&a.input, &options, &codepage, progress)?;
    if a.json {
        println!("{}", r.json());
    } else {
        println!(
            "scene {}{}",
            r.scene_id,
            if r.cached { " (from cache)" } else { "" }
        );
        print_parts(&r.parts);
    }
    Ok(())
}

pub fn scenes(b: &mut Backend, a: &JsonArgs) -> Result<(), Failure> {
    let scenes = b.scenes()?;
    if a.json {
        let list: Vec<_> = scenes
            .iter()
            .map(|(id, file, parts, nodes)| serde_json::json!({"scene_id": id, "file": file, "parts": parts, "nodes": nodes}))
            .collect();
        println!("{}", serde_json::json!({ "scenes": list }));
    } else {
        for (id, file, parts, nodes) in scenes {
            println!("{id}  {file}  ({parts} parts, {nodes} nodes)");
        }
    }
    Ok(())
}

pub fn stats(b: &mut Backend, a: &StatsArgs) -> Result<(), Failure> {
    let s = b.stats(&a.scene)?;
    if a.json {
        println!("{}", s.json());
    } else {
        println!(
            "{} parts, {} instances, {} triangles, {} vertices{}",
            s.parts,
            s.instances,
            s.triangles,
            s.vertices,
            if s.untessellated > 0 {
                format!(", {} parts not tessellated", s.untessellated)
            } else {
                String::new()
            }
        );
        print_parts(&s.per_part);
    }
    Ok(())
}

pub fn retessellate(
    b: &mut Backend,
    a: &RetessellateArgs,
    progress: &Progress,
) -> Result<(), Failure> {
    let params = if a.mesh.any() {
        Some(a.mesh.params()?)
    } else {
        None
    };
    let r = b.retessellate(&a.scene, &a.select.selector(), params, progress)?;
    if a.json {
        println!("{}", r.json());
    } else {
        println!("{} part(s) in {:.2} s", r.parts.len(), r.seconds);
        print_parts(&r.parts);
        for f in &r.failures {
            eprintln!("warning: {f}");
        }
    }
    Ok(())
}
