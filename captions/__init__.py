"""Scene captions (BLIP-2 and the paper's published captions), cached by image content."""
