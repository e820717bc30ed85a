//! What watches a run and what it leaves for people: the Rerun recording
//! ([`recorder`], the one module that talks to Rerun), the progress bar
//! ([`progress`]), and batches of sequences with their summaries
//! ([`batch`]).

pub mod batch;
pub mod progress;
pub mod recorder;
