/* hexagen SITL test: the estimate hexagen's module reads (HEXA_SIM_IN 2), relayed by this module
 * from instance 0 (PX4's estimator and sensors) to instance 1 of the same topics, so that a test can
 * make it stale while PX4's own estimate, and so its commander and stock controllers, stay healthy.
 *
 *   hexa_sitl_relay start            relay vehicle_local_position, vehicle_attitude and
 *                                    vehicle_angular_velocity as they arrive (checked every 2 ms)
 *   hexa_sitl_relay freeze attitude  stop relaying vehicle_attitude (an estimator that stops
 *                                    publishing its attitude); `freeze position` and `freeze rates`
 *                                    likewise, `resume` relays everything again
 *   hexa_sitl_relay reset DX DY      from now on relay the horizontal position moved by (DX, DY) m
 *                                    more, as an estimator reset does: xy_reset_counter counts one
 *                                    more and delta_xy is (DX, DY) (EKF2 resets in SIH only when
 *                                    its GPS fusion restarts, with no control over the size)
 *   hexa_sitl_relay mark TEXT        log "mark: TEXT" (a console line the test finds in the ULog; whether
 *                                    or not the relay runs)
 *   hexa_sitl_relay clock            print "clock: N" with PX4's clock in us (whether or not the relay
 *                                    runs): in lockstep SITL that is the simulated time, which the
 *                                    test waits on when SIH runs faster than real time
 *
 * Why a relay: SIH injects no sensor failures, and stopping EKF2 in flight hangs the shell; a stale
 * input is one the commander does not see at once, the case a module owning the motors must handle. */

#include <inttypes.h>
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
		if (argc >= 1 && strcmp(argv[0], "clock") == 0) { /* PX4's (in lockstep: the simulator's) time */
			PX4_INFO_RAW("clock: %" PRIu64 "\n", hrt_absolute_time());
			return 0;
		}

		if (argc >= 2 && strcmp(argv[0], "mark") == 0) { /* a console line the test finds in the log */
			PX4_INFO("mark: %s", argv[1]);
			return 0;
		}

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

		if (argc >= 2 && strcmp(argv[0], "nan") == 0) { /* NaN in x and y, the valid flags left set */
			if (strcmp(argv[1], "position") == 0) { r->_nan_position = true; }
			else { return print_usage("nan position"); }

			PX4_INFO("nan: %s", argv[1]);
			return 0;
		}

		if (argc >= 3 && strcmp(argv[0], "reset") == 0) {
			const float dx = strtof(argv[1], nullptr);
			const float dy = strtof(argv[2], nullptr);
			r->_reset_dx = dx;
			r->_reset_dy = dy;
			r->_offset_x = r->_offset_x + dx; /* (no compound assignment on a volatile) */
			r->_offset_y = r->_offset_y + dy;
			r->_resets = r->_resets + 1u;
			PX4_INFO("position reset by (%.2f, %.2f)", (double)dx, (double)dy);
			return 0;
		}

		if (argc >= 1 && strcmp(argv[0], "resume") == 0) {
			r->_freeze_attitude = r->_freeze_position = r->_freeze_rates = false;
			r->_nan_position = false;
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
		PRINT_MODULE_USAGE_COMMAND("clock");
		PRINT_MODULE_USAGE_COMMAND("reset");
		PRINT_MODULE_USAGE_COMMAND("nan");
		PRINT_MODULE_USAGE_COMMAND("mark");
		PRINT_MODULE_USAGE_DEFAULT_COMMANDS();
		return 0;
	}

	int print_status() override
	{
		PX4_INFO("frozen: attitude %d position %d rates %d; NaN position %d", _freeze_attitude, _freeze_position,
			 _freeze_rates, _nan_position);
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

		if (_lp_sub.update(&lp) && !_freeze_position) {
			if (_resets > 0) { /* the estimator's own resets, and ours on top */
				lp.x += _offset_x;
				lp.y += _offset_y;
				lp.xy_reset_counter = (uint8_t)(lp.xy_reset_counter + _resets);
				lp.delta_xy[0] = _reset_dx;
				lp.delta_xy[1] = _reset_dy;
			}

			if (_nan_position) { /* an estimator that publishes NaN and still calls it valid */
				lp.x = NAN;
				lp.y = NAN;
			}

			_lp_pub.publish(lp);
		}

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
	volatile bool _nan_position{false};
	volatile float _offset_x{0.0f};
	volatile float _offset_y{0.0f};
	volatile float _reset_dx{0.0f};
	volatile float _reset_dy{0.0f};
	volatile unsigned _resets{0};
};

ModuleBase::Descriptor HexaSitlRelay::desc{task_spawn, custom_command, print_usage};

extern "C" __EXPORT int hexa_sitl_relay_main(int argc, char *argv[])
{
	return ModuleBase::main(HexaSitlRelay::desc, argc, argv);
}
