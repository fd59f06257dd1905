//! The library half of the `armpose` command: the service set (its config file and the
//! supervisor of the stage processes), for the command and for tools that read a pipeline config.

pub mod pipeline;
