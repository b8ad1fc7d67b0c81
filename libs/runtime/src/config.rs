//! The service config file: TOML, one section per service (`[camera]`, `[reid]`, …).
//! A missing section or key takes the paper's default; an unknown key is an
//! error that names the file and the key, so a typo never silently falls back.
//! A non-finite number (TOML allows `nan` and `inf`) is refused, naming its
//! key: no gain, threshold or limit of rpf means anything as NaN or infinity,
//! and a NaN compares false with everything, so it would pass every check.

use std::path::Path;

use serde::de::DeserializeOwned;

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("config {path}")]
    Read {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("config {path}")]
    Parse {
        path: String,
        #[source]
        source: toml::de::Error,
    },
    #[error("config {path}, section [{section}]: {reason}")]
    Section { path: String, section: String, reason: String },
}

/// Loads `[section]` of `path` into `T`; `T::default()` when there is no file.
pub fn load_section<T: DeserializeOwned + Default>(path: Option<&Path>, section: &str) -> Result<T, ConfigError> {
    let Some(path) = path else {
        return Ok(T::default());
    };
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read { path: path.display().to_string(), source })?;
    parse_section(&text, &path.display().to_string(), section)
}

/// As [`load_section`], from text; `origin` names it in errors.
pub fn parse_section<T: DeserializeOwned + Default>(text: &str, origin: &str, section: &str) -> Result<T, ConfigError> {
    let table: toml::Table = toml::from_str(text).map_err(|source| ConfigError::Parse { path: origin.to_string(), source })?;
    match table.get(section) {
        None => Ok(T::default()),
        Some(value) => {
            if let Some(key) = non_finite(value, section) {
                return Err(ConfigError::Section { path: origin.to_string(), section: section.to_string(), reason: format!("{key} is not a finite number") });
            }
            value.clone().try_into().map_err(|e: toml::de::Error| ConfigError::Section {
                path: origin.to_string(),
                section: section.to_string(),
                reason: e.message().to_string(),
            })
        }
    }
}

/// The dotted key of the first non-finite float under `value`, if any.
fn non_finite(value: &toml::Value, at: &str) -> Option<String> {
    match value {
        toml::Value::Float(f) if !f.is_finite() => Some(at.to_string()),
        toml::Value::Table(t) => t.iter().find_map(|(k, v)| non_finite(v, &format!("{at}.{k}"))),
        toml::Value::Array(a) => a.iter().enumerate().find_map(|(i, v)| non_finite(v, &format!("{at}[{i}]"))),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Default, PartialEq, serde::Deserialize)]
    #[serde(default, deny_unknown_fields)]
    struct Demo {
        rate: f32,
        name: String,
    }

    #[test]
    fn missing_section_gives_defaults_and_keys_override() {
        let d: Demo = parse_section("[other]\nx = 1\n", "t.toml", "demo").unwrap();
        assert_eq!(d, Demo::default());
        let d: Demo = parse_section("[demo]\nrate = 2.5\n", "t.toml", "demo").unwrap();
        assert_eq!(d.rate, 2.5);
    }

    #[test]
    fn unknown_key_names_file_section_and_key() {
        let err = parse_section::<Demo>("[demo]\nrat = 2.5\n", "t.toml", "demo").unwrap_err().to_string();
        assert!(err.contains("t.toml") && err.contains("[demo]") && err.contains("rat"), "{err}");
    }

    #[test]
    fn nan_and_infinity_are_refused_with_their_key() {
        for bad in ["nan", "-nan", "inf", "-inf"] {
            let err = parse_section::<Demo>(&format!("[demo]\nrate = {bad}\n"), "t.toml", "demo").unwrap_err().to_string();
            assert!(err.contains("t.toml") && err.contains("demo.rate") && err.contains("not a finite number"), "{bad}: {err}");
        }
        // Nested tables and arrays too; another section's NaN is not this one's business.
        assert!(non_finite(&toml::from_str::<toml::Value>("[a.b]\nc = [1.0, nan]\n").unwrap(), "x").is_some_and(|k| k == "x.a.b.c[1]"));
        let d: Demo = parse_section("[other]\nx = nan\n[demo]\nrate = 1.5\n", "t.toml", "demo").unwrap();
        assert_eq!(d.rate, 1.5);
    }

    #[test]
    fn missing_file_is_named() {
        let err = load_section::<Demo>(Some(Path::new("/no/such.toml")), "demo").unwrap_err().to_string();
        assert!(err.contains("/no/such.toml"), "{err}");
    }
}
