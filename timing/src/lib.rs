//! The loop's timing: the deadline rule and the miss classes ([`deadline`]), the
//! latency histograms ([`histogram`]) and the vCPU steal time ([`steal`]). Pure
//! accounting on timestamps: nothing here reads a clock but the steal time's /proc.

pub mod deadline;
pub mod histogram;
pub mod periodic;
pub mod stats;
pub mod steal;
