"""What drives the nodes' loops in each ``time_mode``: tick grid, triggers, lockstep handshake."""
