"""Gain tables: offline design (Riccati, Lyapunov factorizations), file format, loading."""
