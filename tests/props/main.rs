//! Property tests: the controller's and the follow loop's invariants, and the parsers of outside
//! input.

mod controller_props;
mod follow_props;
mod parser_props;
mod wire_props;
