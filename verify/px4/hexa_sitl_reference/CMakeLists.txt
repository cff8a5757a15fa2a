# hexagen's SITL test only: publishes the test's trajectory_setpoint (and, for PX4's own
# controllers in Offboard mode, offboard_control_mode). Not part of the generated module.
px4_add_module(
	MODULE modules__hexa_sitl_reference
	MAIN hexa_sitl_reference
	SRCS
		hexa_sitl_reference.cpp
	DEPENDS
		px4_work_queue
)
