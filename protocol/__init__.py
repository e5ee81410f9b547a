"""The wire contract every reformation process shares.

Importing this package is cheap and pulls in no Zenoh or MCAP: those live in
``protocol.bus`` and ``protocol.recording``, imported only by the edges.
"""
