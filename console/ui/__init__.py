"""The therapist console in the browser (viser): panels, live plots, 3D scene, sessions."""
