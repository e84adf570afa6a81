//! Every WGSL kernel parses and validates offline, with no GPU.

#[test]
fn every_shader_parses_and_validates() {
    let shaders = heightformer::ops::all_shaders();
    let on_disk = std::fs::read_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/shaders"))
        .unwrap()
        .filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "wgsl"))
        .count();
    // common.wgsl is prepended to others rather than compiled alone.
    assert_eq!(shaders.len() + 1, on_disk, "a shader in shaders/ is not registered in ops::all_shaders()");
    for s in shaders {
        let module = naga::front::wgsl::parse_str(s.wgsl).unwrap_or_else(|e| panic!("{}: {}", s.name, e.emit_to_string(s.wgsl)));
        let mut v = naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::all());
        v.validate(&module).unwrap_or_else(|e| panic!("{}: {}", s.name, e.emit_to_string(s.wgsl)));
        assert!(!module.entry_points.is_empty(), "{} has no entry point", s.name);
    }
}
