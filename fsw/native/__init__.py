"""The compiled layer's plumbing: arrays bound by address, entry points called without the
dispatcher, the plant's compiled A(x), B(x) and prepare (the contract: docs/native.md)."""
