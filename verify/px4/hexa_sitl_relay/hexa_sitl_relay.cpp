/* hexagen SITL test: the estimate hexagen's module reads (HEXA_SIM_IN 2), relayed by this module
 * from instance 0 (PX4's estimator and sensors) to instance 1 of the same topics, so that a test can
 * make it stale while PX4's own estimate, and so its commander and stock controllers, stay healthy.
 *
 *   hexa_sitl_relay start            relay vehicle_local_position, vehicle_attitude and
 *                                    vehicle_angular_velocity as they arrive (checked every 2 ms)
 *   hexa_sitl_relay freeze attitude  stop relaying vehicle_attitude (an estimator that stops
 *                                    publishing its attitude); `freeze position` and `freeze rates`
 *                                    likewise, `resume` relays everything again
 *
 * Why a relay: SIH injects no sensor failures, and stopping EKF2 in flight hangs the shell; a stale
 * input is one the commander does not see at once, the case a module owning the motors must handle. */

#include <stdlib.h>
#include <string.h>

#include <drivers/drv_hrt.h>
#include <px4_platform_common/module.h>
#include <px4_platform_common/px4_work_queue/ScheduledWorkItem.hpp>
#include <uORB/PublicationMulti.hpp>
#include <uORB/Subscription.hpp>
#include <uORB/topics/vehicle_angular_velocity.h>
#include <uORB/topics/vehicle_attitude.h>
#include <uORB/topics/vehicle_local_position.h>

class HexaSitlRelay : public ModuleBase, public px4::ScheduledWorkItem
{
public:
	static Descriptor desc;

	HexaSitlRelay() : ScheduledWorkItem(MODULE_NAME, px4::wq_configurations::rate_ctrl) {}

	static int task_spawn(int argc, char *argv[])
	{
		HexaSitlRelay *r = new HexaSitlRelay();
		desc.object.store(r);
		desc.task_id = task_id_is_work_queue;
		r->ScheduleOnInterval(2000);
		return PX4_OK;
	}

	static int custom_command(int argc, char *argv[])
	{
		HexaSitlRelay *r = static_cast<HexaSitlRelay *>(desc.object.load());

		if (r == nullptr) {
			return print_usage("not running");
		}

		if (argc >= 2 && strcmp(argv[0], "freeze") == 0) {
			if (strcmp(argv[1], "attitude") == 0) { r->_freeze_attitude = true; }
			else if (strcmp(argv[1], "position") == 0) { r->_freeze_position = true; }
			else if (strcmp(argv[1], "rates") == 0) { r->_freeze_rates = true; }
			else { return print_usage("freeze attitude|position|rates"); }

			PX4_INFO("frozen: %s", argv[1]);
			return 0;
		}

		if (argc >= 1 && strcmp(argv[0], "resume") == 0) {
			r->_freeze_attitude = r->_freeze_position = r->_freeze_rates = false;
			PX4_INFO("relaying everything");
			return 0;
		}

		return print_usage("unknown command");
	}

	static int print_usage(const char *reason = nullptr)
	{
		if (reason) {
			PX4_WARN("%s", reason);
		}

		PRINT_MODULE_USAGE_NAME("hexa_sitl_relay", "test");
		PRINT_MODULE_USAGE_COMMAND("start");
		PRINT_MODULE_USAGE_COMMAND("freeze");
		PRINT_MODULE_USAGE_COMMAND("resume");
		PRINT_MODULE_USAGE_DEFAULT_COMMANDS();
		return 0;
	}

	int print_status() override
	{
		PX4_INFO("frozen: attitude %d position %d rates %d", _freeze_attitude, _freeze_position, _freeze_rates);
		return 0;
	}

private:
	void Run() override
	{
		if (should_exit()) {
			ScheduleClear();
			exit_and_cleanup(desc);
			return;
		}

		vehicle_local_position_s lp;
		vehicle_attitude_s att;
		vehicle_angular_velocity_s rates;

		if (_lp_sub.update(&lp) && !_freeze_position) { _lp_pub.publish(lp); }

		if (_att_sub.update(&att) && !_freeze_attitude) { _att_pub.publish(att); }

		if (_rates_sub.update(&rates) && !_freeze_rates) { _rates_pub.publish(rates); }
	}

	uORB::Subscription _lp_sub{ORB_ID(vehicle_local_position), 0};
	uORB::Subscription _att_sub{ORB_ID(vehicle_attitude), 0};
	uORB::Subscription _rates_sub{ORB_ID(vehicle_angular_velocity), 0};
	uORB::PublicationMulti<vehicle_local_position_s> _lp_pub{ORB_ID(vehicle_local_position)};
	uORB::PublicationMulti<vehicle_attitude_s> _att_pub{ORB_ID(vehicle_attitude)};
	uORB::PublicationMulti<vehicle_angular_velocity_s> _rates_pub{ORB_ID(vehicle_angular_velocity)};
	volatile bool _freeze_attitude{false};
	volatile bool _freeze_position{false};
	volatile bool _freeze_rates{false};
};

ModuleBase::Descriptor HexaSitlRelay::desc{task_spawn, custom_command, print_usage};

extern "C" __EXPORT int hexa_sitl_relay_main(int argc, char *argv[])
{
	return ModuleBase::main(HexaSitlRelay::desc, argc, argv);
}
