//! The field tables: one description of every payload, written once next to the
//! struct by the [`payload!`](crate::payload) macro, from which the MCAP schemas,
//! the Python and C mirrors and the contract document are generated
//! ([`crate::generate`]).

/// The CDR encapsulation header of a little-endian plain CDR message (also
/// `crate::cdr::HEADER_LE`).
pub const HEADER_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// The scalar kind of a field (arrays repeat one kind).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scalar {
    /// Unsigned 8-bit integer.
    U8,
    /// Unsigned 32-bit integer.
    U32,
    /// Unsigned 64-bit integer.
    U64,
    /// IEEE-754 binary64.
    F64,
}

impl Scalar {
    /// Size in bytes.
    pub const fn size(self) -> usize {
        match self {
            Scalar::U8 => 1,
            Scalar::U32 => 4,
            Scalar::U64 | Scalar::F64 => 8,
        }
    }

    /// Rust spelling.
    pub const fn rust(self) -> &'static str {
        match self {
            Scalar::U8 => "u8",
            Scalar::U32 => "u32",
            Scalar::U64 => "u64",
            Scalar::F64 => "f64",
        }
    }

    /// C spelling (`<stdint.h>`).
    pub const fn c(self) -> &'static str {
        match self {
            Scalar::U8 => "uint8_t",
            Scalar::U32 => "uint32_t",
            Scalar::U64 => "uint64_t",
            Scalar::F64 => "double",
        }
    }

    /// Python `ctypes` spelling.
    pub const fn ctypes(self) -> &'static str {
        match self {
            Scalar::U8 => "ctypes.c_uint8",
            Scalar::U32 => "ctypes.c_uint32",
            Scalar::U64 => "ctypes.c_uint64",
            Scalar::F64 => "ctypes.c_double",
        }
    }

    /// Whether it is a floating-point kind.
    pub const fn is_float(self) -> bool {
        matches!(self, Scalar::F64)
    }
}

/// A type that can be a payload field: a scalar or a fixed array of scalars.
pub trait WireField: Copy {
    /// The scalar kind.
    const KIND: Scalar;
    /// Number of scalars (1 for a scalar, N for `[T; N]`).
    const LEN: usize;
    /// Whether the field is an array (even of length 1).
    const ARRAY: bool;
    /// All bits zero (the default of every field).
    const ZERO: Self;
    /// Appends the value as little-endian CDR (every bit kept, NaN included),
    /// padding `out` first to the scalar's alignment (relative to `base`, the start
    /// of the CDR body).
    fn write_cdr(&self, out: &mut Vec<u8>, base: usize);
    /// Reads the value from a CDR body at `*pos` (aligned first), advancing `*pos`;
    /// `None` if the body is too short.
    fn read_cdr(body: &[u8], pos: &mut usize) -> Option<Self>;
    /// Whether every floating-point scalar of the value is finite (integers always
    /// are).
    fn is_finite(&self) -> bool;
    /// Writes the value's little-endian bytes into `out` at `*at`, advancing `*at`;
    /// what does not fit in `out` is left out (callers size `out` to the payload).
    fn put_le(&self, out: &mut [u8], at: &mut usize);
}

/// Pads `out` with zeros to a multiple of `align` bytes after `base`.
#[inline]
fn cdr_align(out: &mut Vec<u8>, base: usize, align: usize) {
    while !(out.len() - base).is_multiple_of(align) {
        out.push(0);
    }
}

macro_rules! scalar {
    ($t:ty, $k:ident, $zero:expr, $finite:expr) => {
        impl WireField for $t {
            const KIND: Scalar = Scalar::$k;
            const LEN: usize = 1;
            const ARRAY: bool = false;
            const ZERO: Self = $zero;
            #[inline]
            fn write_cdr(&self, out: &mut Vec<u8>, base: usize) {
                cdr_align(out, base, core::mem::size_of::<$t>());
                out.extend_from_slice(&self.to_le_bytes());
            }
            #[inline]
            fn read_cdr(body: &[u8], pos: &mut usize) -> Option<Self> {
                const N: usize = core::mem::size_of::<$t>();
                let at = pos.div_ceil(N) * N;
                let bytes: [u8; N] = body.get(at..at + N)?.try_into().ok()?;
                *pos = at + N;
                Some(<$t>::from_le_bytes(bytes))
            }
            #[inline]
            fn is_finite(&self) -> bool {
                let f: fn(&$t) -> bool = $finite;
                f(self)
            }
            #[inline]
            fn put_le(&self, out: &mut [u8], at: &mut usize) {
                const N: usize = core::mem::size_of::<$t>();
                if let Some(dst) = out.get_mut(*at..*at + N) {
                    dst.copy_from_slice(&self.to_le_bytes());
                }
                *at += N;
            }
        }
    };
}

scalar!(u8, U8, 0, |_| true);
scalar!(u32, U32, 0, |_| true);
scalar!(u64, U64, 0, |_| true);
scalar!(f64, F64, 0.0, |v| f64::is_finite(*v));

impl<T: WireField, const N: usize> WireField for [T; N] {
    const KIND: Scalar = T::KIND;
    const LEN: usize = N * T::LEN;
    const ARRAY: bool = true;
    const ZERO: Self = [T::ZERO; N];
    #[inline]
    fn write_cdr(&self, out: &mut Vec<u8>, base: usize) {
        for v in self {
            v.write_cdr(out, base);
        }
    }
    #[inline]
    fn read_cdr(body: &[u8], pos: &mut usize) -> Option<Self> {
        let mut out = [T::ZERO; N];
        for v in &mut out {
            *v = T::read_cdr(body, pos)?;
        }
        Some(out)
    }
    #[inline]
    fn is_finite(&self) -> bool {
        self.iter().all(T::is_finite)
    }
    #[inline]
    fn put_le(&self, out: &mut [u8], at: &mut usize) {
        for v in self {
            v.put_le(out, at);
        }
    }
}

/// One field of a payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FieldDesc {
    /// Field name, the same in every mirror.
    pub name: &'static str,
    /// Scalar kind.
    pub kind: Scalar,
    /// Number of scalars.
    pub len: usize,
    /// Whether the field is an array.
    pub array: bool,
    /// Byte offset in the `#[repr(C)]` struct.
    pub offset: usize,
    /// Unit (SI), or `1` for counts and `-` for bit sets, ids and padding.
    pub unit: &'static str,
    /// Meaning: the field's doc comment, one line per source line.
    pub doc: &'static str,
}

impl FieldDesc {
    /// Size in bytes.
    pub const fn size(&self) -> usize {
        self.kind.size() * self.len
    }

    /// The doc comment as one line of prose.
    pub fn doc_line(&self) -> String {
        one_line(self.doc)
    }
}

/// One payload type of the contract.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PayloadDesc {
    /// Rust (and C, Python) struct name.
    pub name: &'static str,
    /// iceoryx2 type name, versioned (`maglev::…Vn`) except for the handshake.
    pub type_name: &'static str,
    /// `size_of`, bytes.
    pub size: usize,
    /// `align_of`, bytes.
    pub align: usize,
    /// What the payload is: the struct's doc comment.
    pub doc: &'static str,
    /// The fields in declaration (and memory) order.
    pub fields: &'static [FieldDesc],
}

impl PayloadDesc {
    /// The doc comment as one line of prose.
    pub fn doc_line(&self) -> String {
        one_line(self.doc)
    }

    /// The field called `name`.
    pub fn field(&self, name: &str) -> Option<&FieldDesc> {
        self.fields.iter().find(|f| f.name == name)
    }
}

/// Joins doc-comment lines (each with its leading space) into one line.
pub fn one_line(doc: &str) -> String {
    doc.lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join(" ")
}

/// A payload with a field table.
pub trait Described {
    /// The table.
    const DESC: PayloadDesc;
    /// Appends the payload as one CDR message (little-endian encapsulation header,
    /// then every field in order at its natural alignment): what the logger
    /// records, every bit kept. The body is the `#[repr(C)]` layout without the
    /// trailing padding.
    fn write_cdr(&self, out: &mut Vec<u8>);
    /// Reads a message written by [`Described::write_cdr`], every bit as recorded;
    /// `None` if it is not a little-endian CDR message of this payload.
    fn read_cdr(message: &[u8]) -> Option<Self>
    where
        Self: Sized;
    /// Whether every floating-point field is finite.
    fn all_finite(&self) -> bool;
    /// The simulated content of the sample as little-endian bytes in field order,
    /// every field but the host stamp `publish_time_ns`, written into `out` (at
    /// least `DESC.size` bytes); returns the length. Two runs that simulate the same
    /// thing give the same bytes whatever process or machine ran them: hashing them
    /// sample after sample gives a run's trajectory digest.
    fn canonical_bytes(&self, out: &mut [u8]) -> usize;
}

/// Length of [`Described::canonical_bytes`] of `desc`'s payload.
pub const fn canonical_len(desc: &PayloadDesc) -> usize {
    let mut n = 0;
    let mut i = 0;
    while i < desc.fields.len() {
        let f = &desc.fields[i];
        if !is_publish_stamp(f.name) {
            n += f.size();
        }
        i += 1;
    }
    n
}

/// Whether a field name is the host publish stamp left out of the canonical bytes.
pub const fn is_publish_stamp(name: &str) -> bool {
    let (a, b) = (name.as_bytes(), b"publish_time_ns");
    if a.len() != b.len() {
        return false;
    }
    let mut i = 0;
    while i < a.len() {
        if a[i] != b[i] {
            return false;
        }
        i += 1;
    }
    true
}

/// Declares a wire payload once: the `#[repr(C)]` struct with its iceoryx2 type name
/// and doc comments, and its [`PayloadDesc`] (every field's name, type, offset,
/// unit and meaning) as [`Described::DESC`].
///
/// Each field carries `#[unit = "…"]` after its doc comment.
#[macro_export]
macro_rules! payload {
    (
        $(#[doc = $sdoc:literal])*
        #[type_name = $tn:tt]
        pub struct $name:ident {
            $(
                $(#[doc = $fdoc:literal])*
                #[unit = $unit:literal]
                pub $field:ident : $ty:ty,
            )*
        }
    ) => {
        $(#[doc = $sdoc])*
        #[derive(Debug, Clone, Copy, PartialEq)]
        #[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
        #[repr(C)]
        #[cfg_attr(feature = "iceoryx2", type_name($tn))]
        pub struct $name {
            $(
                $(#[doc = $fdoc])*
                pub $field: $ty,
            )*
        }

        impl Default for $name {
            /// Every field zero.
            fn default() -> Self {
                $name {
                    $($field: <$ty as $crate::desc::WireField>::ZERO,)*
                }
            }
        }

        impl $crate::desc::Described for $name {
            const DESC: $crate::desc::PayloadDesc = $crate::desc::PayloadDesc {
                name: stringify!($name),
                type_name: $tn,
                size: core::mem::size_of::<$name>(),
                align: core::mem::align_of::<$name>(),
                doc: concat!($($sdoc, "\n"),*),
                fields: &[
                    $(
                        $crate::desc::FieldDesc {
                            name: stringify!($field),
                            kind: <$ty as $crate::desc::WireField>::KIND,
                            len: <$ty as $crate::desc::WireField>::LEN,
                            array: <$ty as $crate::desc::WireField>::ARRAY,
                            offset: core::mem::offset_of!($name, $field),
                            unit: $unit,
                            doc: concat!($($fdoc, "\n"),*),
                        },
                    )*
                ],
            };

            fn write_cdr(&self, out: &mut Vec<u8>) {
                out.extend_from_slice(&$crate::desc::HEADER_LE);
                let base = out.len();
                $(
                    $crate::desc::WireField::write_cdr(&self.$field, out, base);
                )*
            }

            fn read_cdr(message: &[u8]) -> Option<Self> {
                if message.get(..2) != Some(&$crate::desc::HEADER_LE[..2]) {
                    return None;
                }
                let body = message.get($crate::desc::HEADER_LE.len()..)?;
                let mut _pos = 0usize;
                Some($name {
                    $($field: <$ty as $crate::desc::WireField>::read_cdr(body, &mut _pos)?,)*
                })
            }

            #[inline]
            fn all_finite(&self) -> bool {
                true $(&& $crate::desc::WireField::is_finite(&self.$field))*
            }

            #[inline]
            fn canonical_bytes(&self, out: &mut [u8]) -> usize {
                let mut at = 0usize;
                $(
                    if !$crate::desc::is_publish_stamp(stringify!($field)) {
                        $crate::desc::WireField::put_le(&self.$field, out, &mut at);
                    }
                )*
                at
            }
        }
    };
}
