//! Every WGSL kernel parses and validates offline, with no GPU.

#[test]
fn every_shader_parses_and_validates() {
    let shaders = heightformer::ops::all_shaders();
    let on_disk = std::fs::read_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/shaders"))
        .unwrap()
        .filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "wgsl"))
        .count();
    // common.wgsl, bcast.wgsl and texel_rows.wgsl are put before others
    // rather than compiled alone.
    assert_eq!(shaders.len() + 3, on_disk, "a shader in shaders/ is not registered in ops::all_shaders()");
    let shared: Vec<&str> = shaders.iter().filter(|s| !s.shared.is_empty()).map(|s| s.name).collect();
    assert_eq!(shared, ["conv_bcast", "matmul_bcast", "winograd"], "the users of bcast.wgsl and texel_rows.wgsl");
    for s in shaders {
        // One declaration of each: the parameter struct comes from Rust, the
        // 1-D workgroup size from gpu::WG_1D.
        assert!(!s.body.contains("struct Params"), "{}: declares its own Params; it is generated from the Rust struct", s.name);
        assert!(!s.body.contains("256u") && !s.body.contains("_size(256)"), "{}: a literal workgroup size; use WG_1D", s.name);
        let src = s.wgsl();
        let module = naga::front::wgsl::parse_str(&src).unwrap_or_else(|e| panic!("{}: {}", s.name, e.emit_to_string(&src)));
        let mut v = naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::all());
        v.validate(&module).unwrap_or_else(|e| panic!("{}: {}", s.name, e.emit_to_string(&src)));
        assert!(!module.entry_points.is_empty(), "{} has no entry point", s.name);
    }
}

/// A leaf field: name, byte offset, size.
type Field = (String, usize, usize);

/// Leaf fields (nested structs flattened) of a naga type at `base`.
fn wgsl_leaves(module: &naga::Module, ty: naga::Handle<naga::Type>, name: &str, base: u32, out: &mut Vec<Field>) {
    match &module.types[ty].inner {
        naga::TypeInner::Struct { members, .. } => {
            for m in members {
                wgsl_leaves(module, m.ty, m.name.as_deref().unwrap_or("?"), base + m.offset, out);
            }
        }
        inner => out.push((name.to_string(), base as usize, inner.size(module.to_ctx()) as usize)),
    }
}

/// The struct a shader binds at group 0, binding 0 (its uniform parameters).
fn uniform_params(module: &naga::Module) -> Option<(String, Vec<Field>, usize)> {
    let (_, var) = module
        .global_variables
        .iter()
        .find(|(_, v)| v.space == naga::AddressSpace::Uniform && v.binding.as_ref().is_some_and(|b| b.group == 0 && b.binding == 0))?;
    let mut out = Vec::new();
    wgsl_leaves(module, var.ty, "", 0, &mut out);
    let size = module.types[var.ty].inner.size(module.to_ctx()) as usize;
    Some((module.types[var.ty].name.clone().unwrap_or_default(), out, size))
}

/// Every kernel's Rust parameter struct agrees with the WGSL struct its
/// shader binds, field by field: name, offset and size (and so order); the
/// Rust struct is at least as large, so the uniform upload covers it.
#[test]
fn rust_parameter_structs_match_their_wgsl_structs() {
    let layouts = heightformer::ops::param_layouts();
    assert_eq!(layouts.len(), heightformer::ops::all_shaders().len(), "a shader without its parameter layout");
    for (shader, rust, rust_size) in layouts {
        let module = naga::front::wgsl::parse_str(&shader.wgsl()).unwrap();
        let (name, wgsl, wgsl_size) =
            uniform_params(&module).unwrap_or_else(|| panic!("{}: no uniform at group 0, binding 0", shader.name));
        let rust: Vec<Field> = rust.iter().map(|f| (f.name.to_string(), f.offset, f.size)).collect();
        assert_eq!(rust, wgsl, "{}: Rust Params vs WGSL {name} (name, offset, size)", shader.name);
        assert!(rust_size >= wgsl_size, "{}: Rust Params is {rust_size} bytes, WGSL {name} {wgsl_size}", shader.name);
    }
}
