"""negfb_control."""
