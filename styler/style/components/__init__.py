"""Components beyond the paper: one file each, behind one interface (`base.Component`)."""
