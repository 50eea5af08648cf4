//! A scenario from its configuration to its flight in one process: the TOML
//! configuration and presets ([`config`]), the validation before anything runs
//! ([`validate`]), the run's record and ending ([`record`], [`exit`]), the in-process
//! loop ([`sim`]) and the replay of a real run's timing ([`replay`]).

pub mod config;
pub mod exit;
pub mod record;
pub mod replay;
pub mod sim;
pub mod validate;
