"""Three-way-catalyst conversion efficiency from AFR (thesis appendix D) and run statistics."""
