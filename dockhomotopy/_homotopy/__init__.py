"""Problem-agnostic probability-one homotopy curve tracking: maps, curves and result codes.
Nothing here knows about robots."""
