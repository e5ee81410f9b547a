"""The runtime: processes and the fork server, the run session, the recorder process, security, the Foxglove bridge."""
