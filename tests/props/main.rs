//! Property tests: the controller's invariants and the parsers of outside
//! input.

mod controller_props;
mod parser_props;
