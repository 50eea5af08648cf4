//! Each frame type's layout as text, and its fingerprint (docs/frames.md, Layout
//! fingerprints): what every side of a service compares before the first frame.
//!
//! The field table of a type comes from the type itself ([`layout!`](crate::layout)):
//! its names from a pattern that must list every field (a field added and not listed
//! does not compile), its offsets from `offset_of!`, its sizes from `size_of` and its
//! types from [`FieldType`]. There is no second table to keep in step.
//!
//! The canonical text of a frame has one line per struct: the frame's own first, then
//! every struct it contains, depth first in field order, each once:
//!
//! ```text
//! <struct>=<size>/<align>:<field>:<type>@<offset>;<field>:<type>@<offset>;...\n
//! ```
//!
//! Fields in offset order; sizes, alignments and offsets in decimal; a type is `u16`,
//! `u32`, `u64`, `f64` or a struct's name, followed by its array dimensions outermost
//! first (`[[f64; 4]; 3]` is `f64[3][4]`). The fingerprint is the 64-bit FNV-1a hash of
//! the text's bytes.

use core::mem::size_of;

/// FNV-1a, 64 bits: the offset basis and the prime.
const FNV_OFFSET_BASIS: u64 = 0xcbf2_9ce4_8422_2325;
const FNV_PRIME: u64 = 0x0000_0100_0000_01b3;

/// The 64-bit FNV-1a hash of `bytes`.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(FNV_OFFSET_BASIS, |h, b| {
        (h ^ u64::from(*b)).wrapping_mul(FNV_PRIME)
    })
}

/// A type that can be a frame's field: a number, an array, or a struct with a layout.
pub trait FieldType {
    /// The type's name in the canonical text, without array dimensions.
    fn base_name() -> String;
    /// Its array dimensions, outermost first (`[3][4]`); empty for a number or struct.
    fn dimensions() -> String {
        String::new()
    }
    /// Appends the layout of every struct this type is made of that `out` does not
    /// hold yet: itself first, then what its fields contain, depth first.
    fn structs(_out: &mut Vec<StructLayout>) {}
    /// The type as the canonical text writes it (`f64[3]`, `FrameHeader`).
    fn type_text() -> String {
        Self::base_name() + &Self::dimensions()
    }
}

macro_rules! number_field {
    ($($t:ty),*) => {$(
        impl FieldType for $t {
            fn base_name() -> String {
                stringify!($t).to_owned()
            }
        }
    )*};
}

number_field!(u16, u32, u64, f64);

impl<T: FieldType, const N: usize> FieldType for [T; N] {
    fn base_name() -> String {
        T::base_name()
    }
    fn dimensions() -> String {
        format!("[{N}]{}", T::dimensions())
    }
    fn structs(out: &mut Vec<StructLayout>) {
        T::structs(out)
    }
}

/// A `#[repr(C)]` struct with a field table (written by [`layout!`](crate::layout)).
pub trait Layout: FieldType + Sized {
    /// The struct's own line: its name, size, alignment and fields.
    fn struct_layout() -> StructLayout;
    /// Appends the structs its fields contain (see [`FieldType::structs`]).
    fn nested(out: &mut Vec<StructLayout>);
}

/// One field: its name, its type in the canonical notation, where it starts and how
/// many bytes it takes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FieldLayout {
    pub name: String,
    pub ty: String,
    pub offset: usize,
    pub size: usize,
}

/// A field of `T` of type `F`, read through `project` (which names the field, so that
/// its type is the field's own).
pub fn field<T, F: FieldType>(name: &str, offset: usize, _project: fn(&T) -> &F) -> FieldLayout {
    FieldLayout {
        name: name.to_owned(),
        ty: F::type_text(),
        offset,
        size: size_of::<F>(),
    }
}

/// Appends the structs inside the field `project` names (see [`FieldType::structs`]).
pub fn nested_in<T, F: FieldType>(_project: fn(&T) -> &F, out: &mut Vec<StructLayout>) {
    F::structs(out)
}

/// [`FieldType::structs`] of a struct with a layout: itself, then its fields' structs.
pub fn push_structs<T: Layout>(out: &mut Vec<StructLayout>) {
    let own = T::struct_layout();
    if out.iter().any(|s| s.name == own.name) {
        return;
    }
    out.push(own);
    T::nested(out);
}

/// A struct's line of the canonical text.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StructLayout {
    pub name: String,
    pub size: usize,
    pub align: usize,
    /// In offset order.
    pub fields: Vec<FieldLayout>,
}

impl StructLayout {
    /// A struct's layout with `fields` put in offset order.
    pub fn new(name: String, size: usize, align: usize, mut fields: Vec<FieldLayout>) -> Self {
        fields.sort_by_key(|f| f.offset);
        Self {
            name,
            size,
            align,
            fields,
        }
    }

    /// Its line of the canonical text, without the line end.
    pub fn line(&self) -> String {
        let mut line = format!("{}={}/{}:", self.name, self.size, self.align);
        for f in &self.fields {
            line += &format!("{}:{}@{};", f.name, f.ty, f.offset);
        }
        line
    }

    /// Reads a line as [`StructLayout::line`] writes it (field sizes are not in the
    /// text: they are left 0).
    pub fn parse(line: &str) -> Result<Self, LayoutParseError> {
        let bad = |why: &str| LayoutParseError {
            line: line.to_owned(),
            why: why.to_owned(),
        };
        let (name, rest) = line.split_once('=').ok_or_else(|| bad("no `=`"))?;
        let (shape, fields) = rest.split_once(':').ok_or_else(|| bad("no `:`"))?;
        let (size, align) = shape.split_once('/').ok_or_else(|| bad("no `/`"))?;
        let number = |text: &str, what: &str| {
            text.parse::<usize>()
                .map_err(|_| bad(&format!("{what} `{text}` is not a number")))
        };
        let mut parsed = Vec::new();
        for field in fields.split_terminator(';') {
            let (field_name, typed) = field
                .split_once(':')
                .ok_or_else(|| bad(&format!("field `{field}` has no `:`")))?;
            let (ty, offset) = typed
                .split_once('@')
                .ok_or_else(|| bad(&format!("field `{field}` has no `@`")))?;
            parsed.push(FieldLayout {
                name: field_name.to_owned(),
                ty: ty.to_owned(),
                offset: number(offset, "offset")?,
                size: 0,
            });
        }
        Ok(Self::new(
            name.to_owned(),
            number(size, "size")?,
            number(align, "alignment")?,
            parsed,
        ))
    }
}

/// A line of a layout text that does not read as one.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("layout line `{line}`: {why}")]
pub struct LayoutParseError {
    pub line: String,
    pub why: String,
}

/// A frame's layout: its struct and every struct inside it (the frame's first).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FrameLayout {
    pub structs: Vec<StructLayout>,
}

impl FrameLayout {
    /// The layout of `T`.
    pub fn of<T: Layout>() -> Self {
        let mut structs = Vec::new();
        push_structs::<T>(&mut structs);
        Self { structs }
    }

    /// Reads the lines of a canonical text (or the service attributes' values, in
    /// order).
    pub fn parse<'a>(lines: impl IntoIterator<Item = &'a str>) -> Result<Self, LayoutParseError> {
        let structs = lines
            .into_iter()
            .filter(|l| !l.is_empty())
            .map(StructLayout::parse)
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self { structs })
    }

    /// The frame's own struct.
    pub fn frame(&self) -> Option<&StructLayout> {
        self.structs.first()
    }

    /// The canonical text: every line, each ended by `\n`.
    pub fn text(&self) -> String {
        self.lines().map(|l| l + "\n").collect()
    }

    /// The lines of the canonical text, without their line ends.
    pub fn lines(&self) -> impl Iterator<Item = String> + '_ {
        self.structs.iter().map(StructLayout::line)
    }

    /// FNV-1a 64 of the canonical text.
    pub fn fingerprint(&self) -> u64 {
        fnv1a64(self.text().as_bytes())
    }

    /// How `theirs` differs from this layout, one clause per difference, in the words
    /// `ours_side` and `their_side` name the two sides with ("this process's", "the
    /// run's"); empty if they are the same.
    pub fn differences(
        &self,
        theirs: &FrameLayout,
        ours_side: &str,
        their_side: &str,
    ) -> Vec<String> {
        let mut out = Vec::new();
        for (ours, theirs_struct) in self.structs.iter().map(|s| {
            let same_name = theirs.structs.iter().find(|t| t.name == s.name);
            (s, same_name)
        }) {
            let Some(t) = theirs_struct else {
                out.push(format!(
                    "{ours_side} layout has a struct {} ({} bytes), {their_side} has none",
                    ours.name, ours.size
                ));
                continue;
            };
            struct_differences(ours, t, ours_side, their_side, &mut out);
        }
        for t in &theirs.structs {
            if !self.structs.iter().any(|s| s.name == t.name) {
                out.push(format!(
                    "{their_side} layout has a struct {} ({} bytes), {ours_side} has none",
                    t.name, t.size
                ));
            }
        }
        out
    }
}

/// Every frame type's layout and the iceoryx2 type name it is sent under: the five
/// frames, then the four tap batches. The one list that the checks of every layout
/// (the tests, the docs' tables, the Python package's frames) go through.
pub fn all_layouts() -> [(FrameLayout, &'static str); 9] {
    use crate::{
        CommandFrame, ControlFrame, EstimateFrame, MeasurementFrame, TapBatch, TruthFrame,
    };
    use iceoryx2::prelude::ZeroCopySend;
    fn of<F: crate::Frame>() -> (FrameLayout, &'static str) {
        // SAFETY: `type_name` only returns a static string; the trait's `unsafe` is
        // the promise of a layout, which is not relied on here.
        let type_name = unsafe { <F as ZeroCopySend>::type_name() };
        (FrameLayout::of::<F>(), type_name)
    }
    [
        of::<MeasurementFrame>(),
        of::<EstimateFrame>(),
        of::<CommandFrame>(),
        of::<TruthFrame>(),
        of::<ControlFrame>(),
        of::<TapBatch<MeasurementFrame>>(),
        of::<TapBatch<EstimateFrame>>(),
        of::<TapBatch<CommandFrame>>(),
        of::<TapBatch<TruthFrame>>(),
    ]
}

fn struct_differences(
    ours: &StructLayout,
    theirs: &StructLayout,
    ours_side: &str,
    their_side: &str,
    out: &mut Vec<String>,
) {
    let name = &ours.name;
    for f in &ours.fields {
        match theirs.fields.iter().find(|t| t.name == f.name) {
            None => out.push(format!(
                "{ours_side} {name} has {} at offset {} ({}), {their_side} has no {}",
                f.name, f.offset, f.ty, f.name
            )),
            Some(t) if t.offset != f.offset || t.ty != f.ty => out.push(format!(
                "{ours_side} {name} has {} at offset {} ({}), {their_side} has it at {} ({})",
                f.name, f.offset, f.ty, t.offset, t.ty
            )),
            Some(_) => {}
        }
    }
    for t in &theirs.fields {
        if !ours.fields.iter().any(|f| f.name == t.name) {
            out.push(format!(
                "{their_side} {name} has {} at offset {} ({}), {ours_side} has no {}",
                t.name, t.offset, t.ty, t.name
            ));
        }
    }
    if ours.size != theirs.size || ours.align != theirs.align {
        out.push(format!(
            "{ours_side} {name} is {} bytes aligned to {}, {their_side} {} aligned to {}",
            ours.size, ours.align, theirs.size, theirs.align
        ));
    }
}

/// Implements [`FieldType`] and [`Layout`] for a `#[repr(C)]` struct, from the struct
/// itself: `layout!(Type as "Name", Type { field, ... })` lists every field (the
/// pattern does not compile if one is missing); `"Name"` is the struct's name in the
/// canonical text.
#[macro_export]
macro_rules! layout {
    ($t:ty as $name:expr, $s:ident { $($f:ident),* $(,)? }) => {
        impl $crate::layout::FieldType for $t {
            fn base_name() -> String {
                String::from($name)
            }
            fn structs(out: &mut Vec<$crate::layout::StructLayout>) {
                $crate::layout::push_structs::<Self>(out)
            }
        }
        impl $crate::layout::Layout for $t {
            fn struct_layout() -> $crate::layout::StructLayout {
                let _every_field_is_listed = |v: $t| {
                    let $s { $($f: _),* } = v;
                };
                $crate::layout::StructLayout::new(
                    String::from($name),
                    core::mem::size_of::<$t>(),
                    core::mem::align_of::<$t>(),
                    vec![$($crate::layout::field(
                        stringify!($f),
                        core::mem::offset_of!($t, $f),
                        |s: &$t| &s.$f,
                    )),*],
                )
            }
            fn nested(out: &mut Vec<$crate::layout::StructLayout>) {
                $($crate::layout::nested_in(|s: &$t| &s.$f, out);)*
            }
        }
    };
}

/// Implements `ZeroCopySend` for a frame type with the type name
/// `<prefix>/v<LAYOUT_VERSION>/<fingerprint as 16 hex digits>`, computed once.
///
/// # Safety (of the implementation it writes)
/// The type must be `#[repr(C)]` of fixed-size numbers and such structs only.
#[macro_export]
macro_rules! fingerprinted_type_name {
    ($t:ty, $prefix:expr) => {
        // SAFETY: the caller's type is `#[repr(C)]` of numbers and structs of numbers;
        // its type name carries its layout's fingerprint, so a process with another
        // layout cannot connect to it.
        unsafe impl $crate::iceoryx2::prelude::ZeroCopySend for $t {
            unsafe fn type_name() -> &'static str {
                static NAME: std::sync::OnceLock<String> = std::sync::OnceLock::new();
                NAME.get_or_init(|| $crate::layout::type_name_of::<$t>($prefix))
            }
        }
    };
}

/// `<prefix>/v<LAYOUT_VERSION>/<16 hex digits of T's fingerprint>`.
pub fn type_name_of<T: Layout>(prefix: &str) -> String {
    format!(
        "{prefix}/v{}/{:016x}",
        crate::LAYOUT_VERSION,
        FrameLayout::of::<T>().fingerprint()
    )
}

/// The part of a type name before its fingerprint (`quadloop::MeasurementFrame/v3`),
/// and the fingerprint if it has one.
pub fn split_type_name(name: &str) -> (&str, Option<&str>) {
    match name.rsplit_once('/') {
        Some((prefix, hex)) if hex.len() == 16 && hex.bytes().all(|b| b.is_ascii_hexdigit()) => {
            (prefix, Some(hex))
        }
        _ => (name, None),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv1a64_gives_the_published_test_vectors() {
        // The reference values of the FNV-1a 64-bit hash.
        assert_eq!(fnv1a64(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a64(b"foobar"), 0x8594_4171_f739_67e8);
    }

    #[test]
    fn array_types_read_in_c_order() {
        assert_eq!(<[f64; 3]>::type_text(), "f64[3]");
        assert_eq!(<[[f64; 4]; 3]>::type_text(), "f64[3][4]");
        assert_eq!(u16::type_text(), "u16");
    }

    #[test]
    fn a_line_reads_back_as_written_and_a_bad_one_is_named() {
        let layout = FrameLayout::of::<crate::MeasurementFrame>();
        for s in &layout.structs {
            let back = StructLayout::parse(&s.line()).expect("parses");
            assert_eq!(back.line(), s.line());
        }
        let err = StructLayout::parse("X=8/8:a:u64@zero;").expect_err("bad offset");
        assert!(err.to_string().contains("offset `zero`"), "{err}");
    }

    #[test]
    fn type_names_split_at_their_fingerprint() {
        assert_eq!(
            split_type_name("quadloop::ControlFrame/v3/0123456789abcdef"),
            ("quadloop::ControlFrame/v3", Some("0123456789abcdef"))
        );
        assert_eq!(
            split_type_name("quadloop::ControlFrame/v3"),
            ("quadloop::ControlFrame/v3", None)
        );
    }
}
