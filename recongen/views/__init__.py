"""Views of a mesh: settings, depth rendering, clouds in the object frame, SDF labels."""
