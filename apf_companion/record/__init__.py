"""The flight recorder (issue 24): MCAP files for Foxglove, and the live view.

- ``scene``: domain values -> Foxglove's well-known messages (pure);
- ``recorder``: `Recorder`, the daemon's: the queue, the writer thread, the files, the server.

docs/recording.md lists the channels; DESIGN.md says why foxglove-sdk writes and `mcap` reads.
"""
