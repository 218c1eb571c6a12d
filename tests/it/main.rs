//! The integration tests, one binary so that the crate and its dependencies link once.
//!
//! Each module is one area; `api` starts real servers on ephemeral ports, the `*_cli` modules run
//! the built `evomotion` binary, the rest call the library on shipped and generated data.

mod api;
mod cli_errors;
mod demos_cli;
mod demos_filter;
mod demos_retarget;
mod demos_smooth;
mod evolve_answers;
mod evolve_common;
mod evolve_field;
mod evolve_operator;
mod evolve_run;
mod fleet;
mod generate_cli;
mod generate_common;
mod generate_core;
mod generate_hand;
mod generate_limits;
mod golden;
mod quality;
mod report_pareto;
mod report_search;
mod report_table;
mod robot_cli;
mod robot_dynamics;
mod robot_golden;
mod robot_profile_cli;
mod robot_urdf;
mod robots_public;
mod snapshot_cli;
mod snapshot_files;
mod svg_common;
mod synthetic;
