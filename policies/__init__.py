"""Policies for SoftMimicGen datasets (imported as ``softmimicgen.policies``): BC-RNN-GMM plugin, Diffusion presets."""
