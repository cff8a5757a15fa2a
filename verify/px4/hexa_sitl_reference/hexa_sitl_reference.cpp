/* hexagen SITL test: a trajectory_setpoint generator, so that hexagen's module and PX4's own
 * controllers (in Offboard mode) fly the same reference in the same simulator.
 *
 *   hexa_sitl_reference start HOVER_S RADIUS_M RATE_RADPS [ALT_M [NORTH_M EAST_M]]
 *
 * From `start` it holds the position it finds (at ALT_M above the origin when given; at
 * NORTH_M, EAST_M when given, so that every segment of a test flies the same reference) for
 * HOVER_S seconds, then flies a circle of RADIUS_M at RATE_RADPS that begins at that point
 * (centre RADIUS_M to the west, so the reference starts with a velocity but no position
 * step), heading fixed. Published at 50 Hz with offboard_control_mode (position); the setpoint
 * only while Offboard or an external mode is active. */

#include <math.h>
#include <stdlib.h>

#include <drivers/drv_hrt.h>
#include <px4_platform_common/module.h>
#include <px4_platform_common/px4_work_queue/ScheduledWorkItem.hpp>
#include <uORB/Publication.hpp>
#include <uORB/Subscription.hpp>
#include <uORB/topics/offboard_control_mode.h>
#include <uORB/topics/trajectory_setpoint.h>
#include <uORB/topics/vehicle_local_position.h>
#include <uORB/topics/vehicle_status.h>

class HexaSitlReference : public ModuleBase, public px4::ScheduledWorkItem
{
public:
	static Descriptor desc;

	HexaSitlReference(float hover, float radius, float rate, float alt) :
		ScheduledWorkItem(MODULE_NAME, px4::wq_configurations::nav_and_controllers),
		_hover(hover), _radius(radius), _rate(rate), _alt(alt) {}

	static int task_spawn(int argc, char *argv[])
	{
		if (argc < 4) {
			return print_usage("start HOVER_S RADIUS_M RATE_RADPS [ALT_M [NORTH_M EAST_M [DESCEND_MPS]]]");
		}

		const float alt = (argc > 4) ? static_cast<float>(atof(argv[4])) : NAN;
		HexaSitlReference *r = new HexaSitlReference(static_cast<float>(atof(argv[1])),
				static_cast<float>(atof(argv[2])), static_cast<float>(atof(argv[3])), alt);

		if (argc > 6) {
			r->_north = static_cast<float>(atof(argv[5]));
			r->_east = static_cast<float>(atof(argv[6]));
		}

		if (argc > 7) { /* a landing: the hover point's horizontal position, a sink rate down to the ground */
			r->_descend = static_cast<float>(atof(argv[7]));
		}

		desc.object.store(r);
		desc.task_id = task_id_is_work_queue;
		r->ScheduleOnInterval(20000);
		return PX4_OK;
	}

	static int custom_command(int argc, char *argv[]) { return print_usage("unknown command"); }

	static int print_usage(const char *reason = nullptr)
	{
		if (reason) {
			PX4_WARN("%s", reason);
		}

		PRINT_MODULE_USAGE_NAME("hexa_sitl_reference", "test");
		PRINT_MODULE_USAGE_COMMAND("start");
		PRINT_MODULE_USAGE_DEFAULT_COMMANDS();
		return 0;
	}

	int print_status() override
	{
		PX4_INFO("hover %.1f s, circle r %.2f m at %.3f rad/s, centre N %.2f E %.2f D %.2f", (double)_hover,
			 (double)_radius, (double)_rate, (double)_centre[0], (double)_centre[1], (double)_centre[2]);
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

		const hrt_abstime now = hrt_absolute_time();

		if (_t0 == 0) {
			vehicle_local_position_s lp;

			if (!_lpos_sub.copy(&lp) || !lp.xy_valid || !lp.z_valid) {
				return;
			}

			_t0 = now;
			_yaw = lp.heading;
			/* the circle starts at the hover point: centre RADIUS to the west (ENU -x = NED -y) */
			_start[0] = PX4_ISFINITE(_north) ? _north : lp.x;
			_start[1] = PX4_ISFINITE(_east) ? _east : lp.y;
			_start[2] = PX4_ISFINITE(_alt) ? -_alt : lp.z;
			_centre[0] = _start[0];
			_centre[1] = _start[1] - _radius;
			_centre[2] = _start[2];
		}

		const float t = 1e-6f * static_cast<float>(now - _t0);
		trajectory_setpoint_s sp{};
		sp.yaw = _yaw;
		sp.yawspeed = 0.f;

		if (t < _hover) {
			for (int i = 0; i < 3; ++i) {
				sp.position[i] = _start[i];
				sp.velocity[i] = 0.f;
				sp.acceleration[i] = 0.f;
			}

			if (PX4_ISFINITE(_descend) && _descend > 0.f) { /* the altitude a velocity setpoint alone, as a landing */
				sp.position[2] = NAN;
				sp.velocity[2] = _descend;
				sp.acceleration[2] = NAN;
			}

		} else {
			/* ENU: x = r cos(w tau), y = r sin(w tau) about the centre; NED: north = y, east = x */
			const float tau = t - _hover;
			const float c = cosf(_rate * tau);
			const float s = sinf(_rate * tau);
			sp.position[0] = _centre[0] + _radius * s;
			sp.position[1] = _centre[1] + _radius * c;
			sp.position[2] = _centre[2];
			sp.velocity[0] = _radius * _rate * c;
			sp.velocity[1] = -_radius * _rate * s;
			sp.velocity[2] = 0.f;
			sp.acceleration[0] = -_radius * _rate * _rate * s;
			sp.acceleration[1] = -_radius * _rate * _rate * c;
			sp.acceleration[2] = 0.f;
		}

		for (int i = 0; i < 3; ++i) {
			sp.jerk[i] = NAN;
		}

		offboard_control_mode_s ocm{};
		ocm.position = true;
		ocm.timestamp = now;
		_ocm_pub.publish(ocm);

		/* trajectory_setpoint only in the modes it is for (Offboard, an external mode), as a
		 * well-behaved offboard source: in the commander's failsafe modes (RTL, Land, Descend)
		 * PX4's own FlightModeManager publishes it, and a second writer would fight it */
		vehicle_status_s vs;

		if (_status_sub.update(&vs)) {
			_nav_state = vs.nav_state;
		}

		if (_nav_state == vehicle_status_s::NAVIGATION_STATE_OFFBOARD
		    || (_nav_state >= vehicle_status_s::NAVIGATION_STATE_EXTERNAL1
			&& _nav_state <= vehicle_status_s::NAVIGATION_STATE_EXTERNAL8)) {
			sp.timestamp = now;
			_sp_pub.publish(sp);
		}
	}

	uORB::Subscription _lpos_sub{ORB_ID(vehicle_local_position)};
	uORB::Subscription _status_sub{ORB_ID(vehicle_status)};
	uint8_t _nav_state{0};
	uORB::Publication<trajectory_setpoint_s> _sp_pub{ORB_ID(trajectory_setpoint)};
	uORB::Publication<offboard_control_mode_s> _ocm_pub{ORB_ID(offboard_control_mode)};
	float _hover, _radius, _rate, _alt;
	float _north{NAN};
	float _east{NAN};
	float _descend{NAN};
	float _start[3] {};
	float _centre[3] {};
	float _yaw{0.f};
	hrt_abstime _t0{0};
};

ModuleBase::Descriptor HexaSitlReference::desc{task_spawn, custom_command, print_usage};

extern "C" __EXPORT int hexa_sitl_reference_main(int argc, char *argv[])
{
	return ModuleBase::main(HexaSitlReference::desc, argc, argv);
}
