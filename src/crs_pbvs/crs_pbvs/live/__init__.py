"""The live view: a foxglove-sdk server behind a relay that accepts both Foxglove subprotocols, and its node."""
