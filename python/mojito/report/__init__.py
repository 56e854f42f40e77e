"""What a person reads: result tables, BEV and camera figures, the qualitative figures of the paper's claims."""
