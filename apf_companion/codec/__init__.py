"""Bytes and plain data <-> domain values. Pure: no sockets, no clocks, no pymavlink, no zenoh."""
