"""Control laws behind one interface: the θ-D law and the FSDRE baseline."""
