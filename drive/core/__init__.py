"""Pure numerical core: observer, control laws, references. No clock, no bus, no file."""
