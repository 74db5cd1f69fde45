"""Cooperative flight software: the consensus graph and the follower that flies on it."""
