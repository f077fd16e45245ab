"""needle_gym: ultrasound-guided robotic needle insertion."""
