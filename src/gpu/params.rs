//! Kernel parameter structs: each is declared once, in Rust, with
//! [`gpu_params!`], which also records its field layout. The WGSL struct a
//! shader binds at group 0, binding 0 is generated from that layout
//! ([`wgsl_struct`]) and put in front of the shader's source, so the two
//! cannot disagree; a test still compares them field by field (name, offset,
//! size) through naga's reflection, which catches WGSL's own layout rules.

/// One leaf field of a parameter struct (nested structs flattened).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParamField {
    pub name: &'static str,
    pub offset: usize,
    pub size: usize,
    /// The field's WGSL type.
    pub wgsl: String,
}

/// A value a parameter struct may hold, and its leaf fields.
pub trait ParamLayout {
    /// Leaf fields at `base` bytes, a leaf itself named `name`.
    fn leaves(name: &'static str, base: usize) -> Vec<ParamField>;
}

macro_rules! leaf {
    ($($t:ty),*) => {$(
        impl ParamLayout for $t {
            fn leaves(name: &'static str, base: usize) -> Vec<ParamField> {
                vec![ParamField { name, offset: base, size: std::mem::size_of::<$t>(), wgsl: stringify!($t).into() }]
            }
        }
    )*};
}
leaf!(u32, i32, f32);

impl<T: ParamLayout, const N: usize> ParamLayout for [T; N] {
    fn leaves(name: &'static str, base: usize) -> Vec<ParamField> {
        let elem = T::leaves(name, 0).remove(0).wgsl;
        // Uniform arrays need 16-byte elements, so 2 to 4 scalars are a vector.
        let scalar = matches!(elem.as_str(), "u32" | "i32" | "f32");
        let wgsl = if scalar && (2..=4).contains(&N) { format!("vec{N}<{elem}>") } else { format!("array<{elem}, {N}>") };
        vec![ParamField { name, offset: base, size: std::mem::size_of::<[T; N]>(), wgsl }]
    }
}

/// The WGSL declaration `struct <name> { ... }` of a parameter struct, nested
/// structs flattened into their fields (uniform buffers would pad a nested
/// struct to 16 bytes).
pub fn wgsl_struct<T: ParamLayout>(name: &str) -> String {
    let mut s = format!("struct {name} {{\n");
    for f in T::leaves("", 0) {
        s += &format!("    {}: {},\n", f.name, f.wgsl);
    }
    s + "}\n"
}

/// Declares a `#[repr(C)]` plain-old-data parameter struct and its
/// [`ParamLayout`] (nested parameter structs are flattened into their fields).
macro_rules! gpu_params {
    ($(#[$m:meta])* $vis:vis struct $name:ident { $($(#[$fm:meta])* $fvis:vis $field:ident : $ty:ty),* $(,)? }) => {
        $(#[$m])*
        #[repr(C)]
        #[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
        $vis struct $name { $($(#[$fm])* $fvis $field: $ty),* }

        impl $crate::gpu::ParamLayout for $name {
            fn leaves(_name: &'static str, base: usize) -> Vec<$crate::gpu::ParamField> {
                let mut v = Vec::new();
                $(v.extend(<$ty as $crate::gpu::ParamLayout>::leaves(stringify!($field), base + std::mem::offset_of!($name, $field)));)*
                v
            }
        }
    };
}
pub(crate) use gpu_params;
