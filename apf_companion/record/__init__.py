"""The flight recorder (issue 24): MCAP files for Foxglove, the live view, and the report.

- ``scene``: domain values -> Foxglove's well-known messages (pure);
- ``read``: MCAP files (whole, or cut short by a kill) -> a `Flight` (the `mcap` reader);
- ``report``: a `Flight`'s summary for `apf-companion report` (pure);
- ``recorder``: `Recorder`, the daemon's: the queue, the writer thread, the files, the server.

docs/recording.md lists the channels; DESIGN.md says why foxglove-sdk writes and `mcap` reads.
"""
