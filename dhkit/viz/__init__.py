"""The Meshcat 3D view: the Meshcat process, the scene, the drawer thread and the network view client."""
