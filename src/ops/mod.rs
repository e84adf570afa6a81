//! Kernel families. Each module owns one `shaders/<name>.wgsl`: its parameter
//! struct, its pipelines, its dispatch and the CPU reference its tests use.
