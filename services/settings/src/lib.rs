//! Reading the TOML settings files of `config/` (perception, planner, grasp/IK): one error type
//! that names the file and the field and says what is accepted.

use std::path::Path;

pub mod input;

pub use input::{InputFileError, InputKind};

use serde::de::DeserializeOwned;

/// A settings file that cannot be used: the file, the field, what is wrong and what is accepted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{file}: {field}: {message}")]
pub struct SettingsError {
    pub file: String,
    pub field: String,
    pub message: String,
}

impl SettingsError {
    pub fn new(file: &str, field: &str, message: impl Into<String>) -> Self {
        Self {
            file: file.into(),
            field: field.into(),
            message: message.into(),
        }
    }
}

/// The text of the settings file at `path` (field `file` when it cannot be read).
pub fn read(path: &Path) -> Result<String, SettingsError> {
    input::read_text(path, InputKind::Settings)
        .map_err(|e| SettingsError::new(&path.display().to_string(), "file", e.reason()))
}

/// Settings text deserialized (field `toml`, the parser's message on one line, when it does not
/// fit `T`: bad syntax, an unknown or missing field, a wrong type); `file` names it in errors.
pub fn parse<T: DeserializeOwned>(text: &str, file: &str) -> Result<T, SettingsError> {
    toml::from_str(text)
        .map_err(|e| SettingsError::new(file, "toml", e.to_string().trim_end().replace('\n', " ")))
}

/// The range checks of one settings file, shared by every file's validation: each failure
/// names the file and the field and says what is accepted.
#[derive(Debug, Clone, Copy)]
pub struct Ranges<'a> {
    file: &'a str,
}

impl<'a> Ranges<'a> {
    pub fn new(file: &'a str) -> Self {
        Self { file }
    }

    /// An error of `field` of this file.
    pub fn error(&self, field: &str, message: impl Into<String>) -> SettingsError {
        SettingsError::new(self.file, field, message)
    }

    /// A finite number in `lo..=hi`.
    pub fn within(&self, field: &str, v: f64, lo: f64, hi: f64) -> Result<(), SettingsError> {
        if v.is_finite() && v >= lo && v <= hi {
            Ok(())
        } else {
            Err(self.error(field, format!("{v}: accepted {lo}..={hi}")))
        }
    }

    /// A finite number above `lo` (`lo` itself not accepted) and at most `hi` (which may be
    /// infinite: no upper bound).
    pub fn above(&self, field: &str, v: f64, lo: f64, hi: f64) -> Result<(), SettingsError> {
        if v.is_finite() && v > lo && v <= hi {
            Ok(())
        } else if hi.is_infinite() {
            Err(self.error(field, format!("{v}: accepted a finite number above {lo}")))
        } else {
            Err(self.error(field, format!("{v}: accepted ({lo}, {hi}]")))
        }
    }

    /// A finite number above 0, at most `hi` (infinite: no upper bound).
    pub fn positive(&self, field: &str, v: f64, hi: f64) -> Result<(), SettingsError> {
        self.above(field, v, 0.0, hi)
    }

    /// A whole number in `lo..=hi`.
    pub fn count(&self, field: &str, v: usize, lo: usize, hi: usize) -> Result<(), SettingsError> {
        if (lo..=hi).contains(&v) {
            Ok(())
        } else if hi == usize::MAX {
            Err(self.error(field, format!("{v}: accepted {lo} or more")))
        } else {
            Err(self.error(field, format!("{v}: accepted {lo}..={hi}")))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, serde::Deserialize, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct S {
        rate_hz: f64,
    }

    #[test]
    fn errors_name_the_file_and_the_field() {
        assert_eq!(parse::<S>("rate_hz = 2.0", "s.toml"), Ok(S { rate_hz: 2.0 }));
        let e = parse::<S>("rate_hz = 2.0\ncolour = 1", "s.toml").unwrap_err();
        assert_eq!((e.file.as_str(), e.field.as_str()), ("s.toml", "toml"));
        assert!(e.message.contains("colour") && !e.message.contains('\n'), "{e}");
        let e = parse::<S>("rate_hz = ", "s.toml").unwrap_err();
        assert!(e.to_string().starts_with("s.toml: toml: "), "{e}");
        let r = Ranges::new("s.toml");
        assert_eq!(r.within("a.b", 0.5, 0.0, 1.0), Ok(()));
        assert_eq!(
            r.within("a.b", f64::NAN, 0.0, 1.0).unwrap_err().to_string(),
            "s.toml: a.b: NaN: accepted 0..=1"
        );
        assert_eq!(
            r.positive("a.c", 2.0, 1.0).unwrap_err().message,
            "2: accepted (0, 1]"
        );
        assert_eq!(
            r.positive("a.c", 0.0, f64::INFINITY).unwrap_err().message,
            "0: accepted a finite number above 0"
        );
        assert_eq!(r.above("a.d", 1.0, 1.0, f64::INFINITY).unwrap_err().field, "a.d");
        assert_eq!(
            r.count("a.e", 0, 1, usize::MAX).unwrap_err().message,
            "0: accepted 1 or more"
        );
        assert_eq!(r.count("a.e", 9, 1, 8).unwrap_err().message, "9: accepted 1..=8");
        let e = read(Path::new("/nonexistent/s.toml")).unwrap_err();
        assert_eq!(
            e.to_string().split(": ").take(3).collect::<Vec<_>>(),
            ["/nonexistent/s.toml", "file", "cannot read"]
        );
    }
}
