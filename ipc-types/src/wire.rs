//! The payload trait, validation, and the small fixed-size building blocks of payloads.

use iceoryx2::prelude::ZeroCopySend;

use crate::header::Header;

/// Why a received message was rejected.
#[derive(Debug, Clone, PartialEq)]
pub struct ValidationError {
    /// The payload's type name.
    pub payload: &'static str,
    /// The field at fault (dotted path, with indices).
    pub field: String,
    /// What was wrong and what is accepted.
    pub message: String,
}

impl std::fmt::Display for ValidationError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}: {}", self.payload, self.field, self.message)
    }
}

impl std::error::Error for ValidationError {}

/// A message payload.
///
/// # Safety
/// Implementors are `#[repr(C)]` structs of numbers and arrays of numbers with no implicit padding
/// (explicit `_pad` fields instead), so that the all-zero bit pattern is a valid value and every
/// byte of a value is initialised. [`Payload::as_bytes`] and zeroed loans rely on this.
pub unsafe trait Payload: ZeroCopySend + core::fmt::Debug + Sized + 'static {
    /// The versioned type name, identical to the iceoryx2 type name.
    const TYPE_NAME: &'static str;

    fn header(&self) -> &Header;
    fn header_mut(&mut self) -> &mut Header;

    /// Checks every field: finite numbers, `len <= capacity`, unit quaternions, known enum codes.
    fn validate(&self) -> Result<(), ValidationError>;

    /// The payload's bytes (what is recorded and compared by replay).
    fn as_bytes(&self) -> &[u8] {
        // SAFETY: `Payload` types are padding-free plain data (trait contract).
        unsafe {
            core::slice::from_raw_parts((self as *const Self).cast::<u8>(), core::mem::size_of::<Self>())
        }
    }

    /// A zeroed value on the heap (payloads can be large: a depth frame is 600 kB).
    fn boxed_zeroed() -> Box<Self> {
        let layout = std::alloc::Layout::new::<Self>();
        // SAFETY: the all-zero bit pattern is a valid `Self` (trait contract); layout is non-zero.
        unsafe {
            let p = std::alloc::alloc_zeroed(layout).cast::<Self>();
            if p.is_null() {
                std::alloc::handle_alloc_error(layout);
            }
            Box::from_raw(p)
        }
    }

    /// A copy of a value from recorded bytes, if the length matches.
    fn from_bytes(bytes: &[u8]) -> Option<Box<Self>> {
        if bytes.len() != core::mem::size_of::<Self>() {
            return None;
        }
        let mut v = Self::boxed_zeroed();
        // SAFETY: lengths match and any byte pattern of numbers is a valid value; enum-like
        // codes are plain integers checked by `validate`.
        unsafe {
            core::ptr::copy_nonoverlapping(bytes.as_ptr(), (&mut *v as *mut Self).cast::<u8>(), bytes.len());
        }
        Some(v)
    }
}

/// A 3-vector of metres (or a direction), `[x, y, z]`.
pub type Vec3 = [f64; 3];
/// A rotation as a unit quaternion, `[x, y, z, w]`.
pub type Quat = [f64; 4];

/// Tolerance on a quaternion's norm.
pub const QUAT_NORM_TOL: f64 = 1e-6;

/// A short ASCII label (object class, service name), NUL-padded.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("homearm::Label::v1")]
pub struct Label {
    pub bytes: [u8; Label::CAPACITY],
}

impl Default for Label {
    fn default() -> Self {
        Self {
            bytes: [0; Label::CAPACITY],
        }
    }
}

impl Label {
    pub const CAPACITY: usize = 32;

    /// A label from text; longer text is cut at a character boundary to fit.
    pub fn new(text: &str) -> Self {
        let mut bytes = [0u8; Self::CAPACITY];
        let mut end = text.len().min(Self::CAPACITY);
        while !text.is_char_boundary(end) {
            end -= 1;
        }
        bytes[..end].copy_from_slice(&text.as_bytes()[..end]);
        Self { bytes }
    }

    /// The text up to the first NUL, or `None` if it is not UTF-8.
    pub fn as_str(&self) -> Option<&str> {
        let end = self.bytes.iter().position(|&b| b == 0).unwrap_or(Self::CAPACITY);
        core::str::from_utf8(&self.bytes[..end]).ok()
    }
}

/// Builds [`ValidationError`]s for one payload type.
pub(crate) struct Check {
    pub payload: &'static str,
}

impl Check {
    pub fn err(&self, field: impl Into<String>, message: impl Into<String>) -> ValidationError {
        ValidationError {
            payload: self.payload,
            field: field.into(),
            message: message.into(),
        }
    }

    pub fn len(&self, field: &str, len: u32, capacity: usize) -> Result<usize, ValidationError> {
        if len as usize > capacity {
            Err(self.err(field, format!("{len} exceeds the capacity {capacity}")))
        } else {
            Ok(len as usize)
        }
    }

    pub fn finite(&self, field: &str, values: &[f64]) -> Result<(), ValidationError> {
        match values.iter().position(|v| !v.is_finite()) {
            Some(i) => Err(self.err(
                format!("{field}[{i}]"),
                format!("{} is not a finite number", values[i]),
            )),
            None => Ok(()),
        }
    }

    pub fn finite_f32(&self, field: &str, values: &[f32]) -> Result<(), ValidationError> {
        match values.iter().position(|v| !v.is_finite()) {
            Some(i) => Err(self.err(
                format!("{field}[{i}]"),
                format!("{} is not a finite number", values[i]),
            )),
            None => Ok(()),
        }
    }

    pub fn unit_quat(&self, field: &str, q: &Quat) -> Result<(), ValidationError> {
        self.finite(field, q)?;
        let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        if (n - 1.0).abs() > QUAT_NORM_TOL {
            Err(self.err(
                field,
                format!("quaternion norm {n} is not 1 (within {QUAT_NORM_TOL})"),
            ))
        } else {
            Ok(())
        }
    }

    pub fn code(&self, field: &str, value: u32, max: u32) -> Result<(), ValidationError> {
        if value > max {
            Err(self.err(field, format!("code {value} is unknown; accepted 0..={max}")))
        } else {
            Ok(())
        }
    }

    pub fn flag(&self, field: &str, value: u8) -> Result<(), ValidationError> {
        if value > 1 {
            Err(self.err(field, format!("flag {value} must be 0 or 1")))
        } else {
            Ok(())
        }
    }

    pub fn label(&self, field: &str, l: &Label) -> Result<(), ValidationError> {
        l.as_str()
            .map(|_| ())
            .ok_or_else(|| self.err(field, "label is not UTF-8"))
    }
}

/// Implements [`Payload`] for a struct whose first field is `header: Header`.
macro_rules! payload {
    ($t:ty, $name:literal, |$s:ident, $c:ident| $body:block) => {
        // SAFETY: every payload is `#[repr(C)]` plain data without implicit padding, checked by
        // the layout tests (size equals the sum of the fields).
        unsafe impl $crate::wire::Payload for $t {
            const TYPE_NAME: &'static str = $name;
            fn header(&self) -> &$crate::header::Header {
                &self.header
            }
            fn header_mut(&mut self) -> &mut $crate::header::Header {
                &mut self.header
            }
            fn validate(&self) -> Result<(), $crate::wire::ValidationError> {
                let $c = $crate::wire::Check { payload: $name };
                let $s = self;
                $c.code(
                    "header.source",
                    $s.header.source,
                    $crate::header::Source::MAX,
                )?;
                $body
            }
        }
    };
}
pub(crate) use payload;
