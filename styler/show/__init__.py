"""Pictures of motion: MuJoCo rendering (MP4/GIF, viewer) and plots."""
