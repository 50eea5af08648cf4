//! Field-level validation errors: every rejected input names the field, the value
//! it had and what would have been accepted.

use std::fmt;

/// One rejected configuration or input field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`{field}` = {value}: {expected}")]
pub struct FieldError {
    /// Dotted path of the field, as written in the TOML schema (`observer.eps`).
    pub field: String,
    /// The value that was given, formatted for a human.
    pub value: String,
    /// What would have been accepted.
    pub expected: String,
}

impl FieldError {
    pub fn new(
        field: impl Into<String>,
        value: impl fmt::Debug,
        expected: impl Into<String>,
    ) -> Self {
        Self {
            field: field.into(),
            value: format!("{value:?}"),
            expected: expected.into(),
        }
    }
}

/// Collects field errors so that one validation pass reports every problem at once.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct FieldErrors(pub Vec<FieldError>);

impl FieldErrors {
    pub fn push(&mut self, error: FieldError) {
        self.0.push(error);
    }

    /// `value` must be finite and strictly positive.
    pub fn positive(&mut self, field: &str, value: f64) {
        if !(value.is_finite() && value > 0.0) {
            self.push(FieldError::new(field, value, "must be a finite number > 0"));
        }
    }

    /// `value` must be finite and not negative.
    pub fn non_negative(&mut self, field: &str, value: f64) {
        if !(value.is_finite() && value >= 0.0) {
            self.push(FieldError::new(
                field,
                value,
                "must be a finite number >= 0",
            ));
        }
    }

    /// `value` must be finite (any sign).
    pub fn finite(&mut self, field: &str, value: f64) {
        if !value.is_finite() {
            self.push(FieldError::new(field, value, "must be a finite number"));
        }
    }

    /// Every component of `values` must be finite.
    pub fn finite_all(&mut self, field: &str, values: &[f64]) {
        for (i, v) in values.iter().enumerate() {
            self.finite(&format!("{field}[{i}]"), *v);
        }
    }

    /// `value` must lie in the open-closed interval `(low, high]`.
    pub fn in_range(&mut self, field: &str, value: f64, low: f64, high: f64) {
        if !(value.is_finite() && value > low && value <= high) {
            self.push(FieldError::new(
                field,
                value,
                format!("must be a finite number in ({low}, {high}]"),
            ));
        }
    }

    /// `value` must lie in the closed interval `[low, high]`, `unit` naming its unit in
    /// the message (`"kg"`; empty for none).
    pub fn within(&mut self, field: &str, value: f64, low: f64, high: f64, unit: &str) {
        if !(value.is_finite() && value >= low && value <= high) {
            let unit = if unit.is_empty() {
                String::new()
            } else {
                format!(" {unit}")
            };
            self.push(FieldError::new(
                field,
                value,
                format!("must be a finite number in [{low:e}, {high:e}]{unit}"),
            ));
        }
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    pub fn into_result(self) -> Result<(), Self> {
        if self.0.is_empty() {
            Ok(())
        } else {
            Err(self)
        }
    }
}

impl fmt::Display for FieldErrors {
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

impl std::error::Error for FieldErrors {}
