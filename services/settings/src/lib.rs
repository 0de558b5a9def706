//! Reading the TOML settings files of `config/` (perception, planner, grasp/IK): one error type
//! that names the file and the field and says what is accepted.

use std::path::Path;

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
    std::fs::read_to_string(path)
        .map_err(|e| SettingsError::new(&path.display().to_string(), "file", format!("cannot read: {e}")))
}

/// Settings text deserialized (field `toml`, the parser's message on one line, when it does not
/// fit `T`: bad syntax, an unknown or missing field, a wrong type); `file` names it in errors.
pub fn parse<T: DeserializeOwned>(text: &str, file: &str) -> Result<T, SettingsError> {
    toml::from_str(text)
        .map_err(|e| SettingsError::new(file, "toml", e.to_string().trim_end().replace('\n', " ")))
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
        let e = read(Path::new("/nonexistent/s.toml")).unwrap_err();
        assert_eq!(
            e.to_string().split(": ").take(3).collect::<Vec<_>>(),
            ["/nonexistent/s.toml", "file", "cannot read"]
        );
    }
}
