"""The operator's way into a running station: the commands as data (`requests`), the control
endpoint the station listens on (`endpoint`) and the client scripts and `formation ctl` use
(`client`)."""
