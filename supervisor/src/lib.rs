//! The quadloop supervisor: the command line over the crates that do the work
//! (docs/architecture.md maps them). Its flags, their resolution into a run, the exit
//! codes and the console's report of a run.

#[macro_use]
extern crate quadloop_console;

mod args;
pub mod cli;
mod failure;
mod printer;
mod resolve;
