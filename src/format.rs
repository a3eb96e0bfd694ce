//! Errors shared by the JSON formats (scene, result): each names the file, the field and the value.

use serde::de::DeserializeOwned;
use std::fmt;

/// One problem in one field of one file.
#[derive(Debug, Clone, PartialEq)]
pub struct FieldError {
    pub file: String,
    /// A JSON path such as `frames[3].image`, or `(file)` for the file as a whole.
    pub field: String,
    pub problem: String,
}

impl fmt::Display for FieldError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}: {}", self.file, self.field, self.problem)
    }
}

/// Every problem found in a file, one per line when printed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub struct FormatErrors(pub Vec<FieldError>);

impl fmt::Display for FormatErrors {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, e) in self.0.iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            write!(f, "{e}")?;
        }
        Ok(())
    }
}

/// Collects problems of one file while it is checked.
pub struct Problems {
    file: String,
    list: Vec<FieldError>,
}

impl Problems {
    pub fn new(file: impl Into<String>) -> Self {
        Self {
            file: file.into(),
            list: Vec::new(),
        }
    }

    pub fn add(&mut self, field: impl Into<String>, problem: impl Into<String>) {
        self.list.push(FieldError {
            file: self.file.clone(),
            field: field.into(),
            problem: problem.into(),
        });
    }

    /// Adds a problem unless `ok`.
    pub fn check(&mut self, ok: bool, field: impl Into<String>, problem: impl FnOnce() -> String) {
        if !ok {
            self.add(field, problem());
        }
    }

    /// Adds a problem unless `v` is a finite number inside `range`.
    pub fn number(
        &mut self,
        v: f64,
        range: std::ops::RangeInclusive<f64>,
        field: impl Into<String>,
    ) {
        let ok = v.is_finite() && range.contains(&v);
        self.check(ok, field, || {
            format!("{v} is not in [{}, {}]", range.start(), range.end())
        });
    }

    pub fn finish(self) -> Result<(), FormatErrors> {
        if self.list.is_empty() {
            Ok(())
        } else {
            Err(FormatErrors(self.list))
        }
    }
}

/// Parses JSON, reporting the path of the field that failed and the value's problem.
pub fn parse_json<T: DeserializeOwned>(text: &str, file: &str) -> Result<T, FormatErrors> {
    let de = &mut serde_json::Deserializer::from_str(text);
    serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let field = if path == "." {
            "(file)".to_string()
        } else {
            path
        };
        let mut p = Problems::new(file);
        p.add(field, e.into_inner().to_string());
        p.finish().unwrap_err()
    })
}
