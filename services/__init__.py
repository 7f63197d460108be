"""The uavugv services. Each sub-package is one service; `runtime` is the only code they share."""
