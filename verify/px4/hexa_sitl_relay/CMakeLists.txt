# hexagen's SITL test only: relays the estimate to instance 1 of its topics, where hexagen's module
# reads it with HEXA_SIM_IN 2, so that the test can make it stale. Not part of the generated module.
px4_add_module(
	MODULE modules__hexa_sitl_relay
	MAIN hexa_sitl_relay
	SRCS
		hexa_sitl_relay.cpp
	DEPENDS
		px4_work_queue
)
