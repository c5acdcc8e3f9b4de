"""Layer 5, compression: a learned k-NN policy distilled into a 4-3-1 sigmoid network."""
