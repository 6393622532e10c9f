"""Device contracts and the real-cell drivers. Vendor SDKs are imported only inside the drivers."""
