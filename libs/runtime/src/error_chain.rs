//! An error and every source under it on one line, for logs: a library error
//! names only its own layer (the file, the key) and keeps the cause as its
//! `source()`, so `error = %e` alone would drop the cause.

use std::fmt;

/// `outer: cause: root cause`, as `anyhow`'s `{:#}` prints it.
pub struct ErrorChain<'a>(pub &'a (dyn std::error::Error + 'static));

impl fmt::Display for ErrorChain<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0)?;
        let mut cause = self.0.source();
        while let Some(c) = cause {
            write!(f, ": {c}")?;
            cause = c.source();
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("config {path}")]
    struct Outer {
        path: String,
        #[source]
        source: std::io::Error,
    }

    #[test]
    fn prints_every_layer() {
        let e = Outer { path: "a.toml".into(), source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file") };
        assert_eq!(ErrorChain(&e).to_string(), "config a.toml: no such file");
    }
}
