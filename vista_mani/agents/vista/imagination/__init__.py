"""Visual imagination backends: caption -> image and inpainting (diffusion, retrieval, SD 1.5)."""
